# Two commands for a newcomer: `make run` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.stamp-install

.PHONY: setup run test bench clean

# Editable (-e): the venv runs this checkout's code, so after `git pull` the `bullet-therapy`
# command is the new code; only a change of pyproject.toml (new dependencies, entry points) or
# of this Makefile needs the reinstall. assets/ is found beside the package (world.assets_dir,
# tasks.py), in a checkout and in an editable install alike.
# (setuptools warns of folders named like the package in the working directory: here that
# folder is the package itself, so the warning is silenced, not the install.)
$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	PYTHONWARNINGS="ignore:Editable installation" $(PY) -m pip install --quiet -e ".[test,sounddevice]"
	@# simpleaudio has no Linux wheel and needs the ALSA headers; the program works without it.
	@$(PY) -m pip install --quiet -e ".[audio]" >/dev/null 2>&1 \
	  && echo "audio: simpleaudio installed" \
	  || echo "audio: simpleaudio not installed (needs libasound2-dev: sudo apt-get install libasound2-dev, then rm .venv/.stamp-install; make setup); sounddevice (needs libportaudio2) or wav/none still work"
	touch $(STAMP)

setup: $(STAMP)

run: setup
	$(PY) run_app.py

# ruff first (zero findings, configured in pyproject.toml); pytest exits 5 when it collects
# no test: not a failure of the code under test. The suite runs on every core (pytest-xdist),
# a test file to a worker so that a file's shared fixtures are built once: on the 2-core
# reference machine 6-7 min instead of 9-10 min in one process.
test: setup
	$(PY) -m ruff check .
	$(PY) -m pytest -n auto --dist loadfile; rc=$$?; if [ $$rc -eq 5 ]; then rc=0; fi; exit $$rc

# The quick benchmarks; bench/bench_gui.py (needs an X server), bench_study.py and
# bench_memory.py take minutes and are run by hand (docs/speed.md).
bench: setup
	$(PY) bench/bench_map.py
	$(PY) bench/bench_step.py --tasks --sensitivity

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
