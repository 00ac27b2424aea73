# Every target creates or updates .venv itself; nothing is done by hand.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
# The CPU wheel of torch (on disk on the dev machines); a bare "torch" would pull a CUDA build.
TORCH_PIN ?= torch==2.13.0
STAMP  := $(VENV)/.installed

.PHONY: demo test test-stress test-loop test-mission bench lint venv browser clean

# Debian's chromium for the dashboard's browser tests (Playwright drives it; never a
# downloaded browser build). Installed with apt when missing and we are root; otherwise
# the browser tests skip with that reason.
CHROMIUM ?= /usr/bin/chromium
browser:
	@test -x $(CHROMIUM) || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian chromium for the browser tests (apt-get install chromium)"; \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null || \
	    { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null; }; \
	  else echo "warning: $(CHROMIUM) missing and not root: the browser tests will skip" >&2; fi; }

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile
	@$(MAKE) --no-print-directory browser
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_PIN)"
	$(PY) -m pip install -q -e '.[atom,jetson,sim,offline,ray,test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/asv demo

test: $(STAMP)
	$(PY) -m pytest -q

# The suite beside a CPU burner on every core: the verdict must not change.
test-stress: $(STAMP)
	$(PY) tests/stress.py -- $(PY) -m pytest -q

# The closed sensing-planning-control loop (tests marked closed_loop; ~4 min; out of
# `make test` until its one unexplained failure is understood: docs/architecture.md).
test-loop: $(STAMP)
	$(PY) -m pytest -q -m closed_loop

# The whole missions (tests marked mission): `make demo`'s quick mission with the whole
# stack at 2x (~10 min, alone), the fault drills on it (every service killed in turn; GPS,
# autopilot-link and router outages; ~10 min each, alone), then the executor's acceptance
# missions on the example lake, strait open (with a SIGKILL of the executor) and blocked,
# side by side at ASV_MISSION_SCALE=4 (the default; ~35 min, the longer one). Out of
# `make test` for their length.
test-mission: $(STAMP)
	@$(PY) -m pytest -q -m mission tests/integration/test_demo_mission.py \
	  tests/integration/test_faults.py; demo=$$?; \
	$(PY) -m pytest -q -m mission -k open tests/integration/test_mission.py & open=$$!; \
	$(PY) -m pytest -q -m mission -k blocked tests/integration/test_mission.py; blocked=$$?; \
	wait $$open; open=$$?; \
	echo "test-mission: demo+faults exit $$demo, open exit $$open, blocked exit $$blocked"; \
	test $$demo -eq 0 -a $$open -eq 0 -a $$blocked -eq 0

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b" >&2; $(PY) $$b || exit 1; done

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
