# syntax=docker/dockerfile:1
#
# asv-nav on the Atom PC (x86-64): router, vehicle bridge, controller, sonar, mapper,
# planner, executor and the dashboard, supervised by `asv up` (the `atom` extra: no torch).
# Build from the repository root (the context; atom.Dockerfile.dockerignore beside this
# file trims it, with BuildKit only):
#
#     docker build -f docker/atom.Dockerfile -t asv-nav-atom .               # the Atom (last stage)
#     docker build -f docker/atom.Dockerfile --target sim -t asv-nav-sim .   # + simulator, perception
#
# On the boat (common/stacks/atom.toml: autopilot on /dev/ttyACM0, Ping1D on /dev/ttyUSB0,
# the router and the dashboard on the addresses it names, so host networking):
#     docker run -d --network host --device /dev/ttyACM0 --device /dev/ttyUSB0 \
#         -v asv-state:/var/lib/asv asv-nav-atom
# Mount a directory over /etc/asv (-v /srv/asv:/etc/asv:ro) to run the boat's own stack
# files instead of the bundled ones. The health check's router is the stack's,
# tcp/127.0.0.1:7447 (set ASV_ZENOH_CONNECT when yours differs).
#
# Runtime system libraries: none beyond the base image. Checked on x86-64 by the ELF NEEDED
# entries of every extension module of the atom, sim and jetson extras' wheels (ompl, osqp,
# opencv-python-headless, pymavlink, scipy, numpy, eclipse-zenoh, matplotlib, pillow, torch
# CPU, rasterio): each needs only glibc (libc, libm, libdl, libpthread, librt), libgcc_s,
# libstdc++, zlib and (rasterio, sim only) libexpat, all in python:3.11-slim-bookworm
# (glibc 2.36 >= the wheels' manylinux_2_28); opencv-python-headless needs no libGL.

FROM python:3.11-slim-bookworm AS base

LABEL org.opencontainers.image.title="asv-nav" \
      org.opencontainers.image.description="Navigation stack for an autonomous surface vessel (Zenoh services)" \
      org.opencontainers.image.licenses="BSD-3-Clause" \
      org.opencontainers.image.source="asv-nav (docker/atom.Dockerfile)"

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    XDG_STATE_HOME=/var/lib/asv \
    OMP_NUM_THREADS=1

# The service user (uid 10001, by number in USER): no login, no root; dialout for the
# MAVLink / sonar serial devices.
RUN useradd --uid 10001 --user-group --groups dialout --create-home \
        --shell /usr/sbin/nologin asv \
    && install -d -o asv -g asv -m 0750 /var/lib/asv

# The source tree, installed editable: the perception weights (services/perception/weights/
# *.pt) and the policy schema (docs/policy.schema.json) are read next to the code and are
# not in the wheel's package data.
WORKDIR /opt/asv-nav
COPY pyproject.toml README.md asv_cli.py ./
COPY common/ common/
COPY mission/ mission/
COPY services/ services/
COPY sim/ sim/
COPY offline/ offline/
COPY docs/policy.schema.json docs/
# The bundled stack files (atom.toml, jetson.toml, sim.toml, local.toml): `asv up --stack
# /etc/asv/NAME.toml`; mount a directory over /etc/asv for the boat's own.
COPY common/stacks/ /etc/asv/

VOLUME ["/var/lib/asv"]

# ---------------------------------------------------------------------------------------
# The simulated stack (docker/compose.sim.yaml): the atom extra plus the simulator and
# perception, with the CPU wheel of torch the Makefile pins (a bare "torch" would pull a
# CUDA build on x86-64). The constraint keeps that wheel when the extras are resolved.
FROM base AS sim
RUN pip install --no-cache-dir "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu \
    && printf 'torch==2.13.0\n' > /etc/asv-torch-constraint.txt \
    && pip install --no-cache-dir -c /etc/asv-torch-constraint.txt -e ".[atom,jetson,sim]" \
    && python -m compileall -q /opt/asv-nav \
    && asv run --help
USER 10001:10001
EXPOSE 7447 8080
HEALTHCHECK --interval=30s --timeout=20s --start-period=60s --retries=3 \
    CMD ["asv", "status", "--once", "3"]
ENTRYPOINT ["asv"]
CMD ["up", "--stack", "/etc/asv/sim.toml"]

# ---------------------------------------------------------------------------------------
# The Atom PC (the default target: the last stage).
FROM base AS atom
RUN pip install --no-cache-dir -e ".[atom]" \
    && python -m compileall -q /opt/asv-nav \
    && asv run --help
USER 10001:10001
EXPOSE 7447 8080
# Healthy while the router answers and a health/* heartbeat is heard within 3 s
# (`asv status --once 3`: exit 0; 1 = no heartbeat, 2 = router unreachable). The router is
# $ASV_ZENOH_CONNECT, else tcp/127.0.0.1:7447: atom.toml's, with --network host.
HEALTHCHECK --interval=30s --timeout=20s --start-period=60s --retries=3 \
    CMD ["asv", "status", "--once", "3"]
ENTRYPOINT ["asv"]
CMD ["up", "--stack", "/etc/asv/atom.toml"]
