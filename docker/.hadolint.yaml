# hadolint's settings for docker/*.Dockerfile (tests/test_docker.py runs hadolint with this
# file; any finding not ignored here fails the test).
failure-threshold: info
ignored:
  # Pinning apt package versions: the deadsnakes PPA (jetson.Dockerfile's Python 3.11) keeps
  # only its latest build, so a pinned version stops installing at its next upload.
  - DL3008
trustedRegistries:
  - docker.io
  - nvcr.io
