# cuebench: `make report` (main job) and `make test` work on a fresh machine.
SHELL := /bin/bash
# The supported Python (pyproject.toml's requires-python). PY_SYS names the interpreter that makes the
# virtualenv; when it is left at its default and is not on PATH, `uv venv` provides one.
PY_VERSION := 3.11
PY_SYS ?= python$(PY_VERSION)
# VENV names the virtualenv, so a second one can sit beside .venv (make setup PY_SYS=python3.13 VENV=.venv313).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Small-matrix work: one BLAS thread is much faster on 2 cores (see docs/interrupts.md).
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg
export PYTHONHASHSEED ?= 0
# Bytecode of this project and its virtualenv is written on first import: pip compiles it at install,
# uv does not, and with PYTHONDONTWRITEBYTECODE set (as on these machines) every process the report
# starts (about 20: data builds, kernels, workers) would recompile each module it imports, ~7 s each.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: setup test report report-full bench lab data browser espeak voices readme screenshot clean distclean

setup: $(STAMP)

# The virtualenv from PY_SYS; else (PY_SYS not given) from a uv on PATH, which finds or downloads a
# CPython $(PY_VERSION) (--seed: with pip, as `python -m venv` makes it); else one line on how to get one.
PY_HOWTO := install uv (https://docs.astral.sh/uv/) and rerun, or pyenv (pyenv install $(PY_VERSION)), or your \
	system's python$(PY_VERSION) package; or name an interpreter: make setup PY_SYS=/path/to/python$(PY_VERSION)
define make_venv
if command -v $(PY_SYS) >/dev/null 2>&1; then \
	$(PY_SYS) -m venv $(VENV); \
elif [ "$(origin PY_SYS)" = file ] && command -v uv >/dev/null 2>&1; then \
	echo "$(PY_SYS) is not on PATH: uv venv --seed --python $(PY_VERSION) $(VENV)"; \
	uv venv --quiet --seed --python $(PY_VERSION) $(VENV); \
else \
	echo "cuebench: need Python $(PY_VERSION) (the supported version; $(PY_SYS) is not on PATH): $(PY_HOWTO)" >&2; \
	exit 1; \
fi
endef

# uv installs the same pinned ranges as pip in about 20 s instead of about 2 minutes; pip (with the
# machine's pip configuration) does it when uv cannot be had. --compile-bytecode: uv, unlike pip, leaves the
# packages uncompiled, and a command run outside make with PYTHONDONTWRITEBYTECODE set then compiles every
# module it imports on every run (`cuebench speech` on 75 s of audio: about 2 s of its 3.5 s of CPU).
$(STAMP): pyproject.toml
	@test -x $(PY) || $(make_venv)
	{ $(PY) -m pip install -q 'uv>=0.9,<0.14' && $(PY) -m uv pip install -q --compile-bytecode --python $(PY) -e '.[dev]'; } \
		|| $(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

# Derived data (data/processed) is rebuilt from data/raw when missing.
data: setup voices
	$(PY) -m cuebench.sim.workbench.build_data

# Debian packages: chromium for tests/test_report_browser.py (no downloaded browser), espeak-ng to
# regenerate the speech corpus in data/raw/speech (tests/test_voice.py checks it is reproducible; the
# corpus is committed, so the report does not need it), and the recorded voices of the real-speech
# corpus (cuebench.sim.teacher.real_corpus), which the report and the data builds read: Asterisk's IVR
# prompts in five languages (/usr/share/asterisk/sounds/<lang>_<sex>_<speaker>/, Menardi's Italian
# set among them), codec2's example recordings (/usr/share/codec2/{wav,raw}/) and the Czech and Dutch
# spoken dialogs of the game Fish Fillets NG with the dialog scripts that name each line's character
# (/usr/share/games/fillets-ng/). One file each package installs marks it installed.
# The game and Menardi sets are a 161 MB download (fillets-ng-data 71 MB, its Czech and Dutch sounds 39 and 33 MB,
# Menardi's prompts 19 MB); they installed in 80 s here, besides the Asterisk and codec2 sets.
# `make report` on a fresh machine installs the voices only (chromium and espeak-ng took 55 s here).
CHROMIUM := /usr/bin/chromium
ESPEAK := /usr/bin/espeak-ng
VOICE_PACKAGES := asterisk-core-sounds-en-wav asterisk-core-sounds-es-wav asterisk-core-sounds-fr-wav \
	asterisk-core-sounds-it-wav asterisk-core-sounds-ru-wav asterisk-prompt-it-menardi-wav codec2-examples \
	fillets-ng-data fillets-ng-data-cs fillets-ng-data-nl
VOICE_MARKERS := /usr/share/asterisk/sounds/en_US_f_Allison/hello-world.wav \
	/usr/share/asterisk/sounds/es_MX_f_Allison/hello-world.wav \
	/usr/share/asterisk/sounds/fr_CA_f_June/hello-world.wav \
	/usr/share/asterisk/sounds/it_IT_m_Carlo/hello-world.wav \
	/usr/share/asterisk/sounds/ru_RU_f_IvrvoiceRU/hello-world.wav \
	/usr/share/asterisk/sounds/it_IT_f_Menardi/hello-world.wav \
	/usr/share/codec2/wav/hts1a.wav \
	/usr/share/games/fillets-ng/script/start/dialogs_cs.lua \
	/usr/share/games/fillets-ng/sound/start/cs/1st-m-cotobylo.ogg \
	/usr/share/games/fillets-ng/sound/start/nl/1st-m-cotobylo.ogg
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)
browser: $(CHROMIUM)
espeak: $(ESPEAK)
voices: $(VOICE_MARKERS)

define apt_install
	@command -v apt-get >/dev/null 2>&1 || { echo "need Debian's apt-get to install $(1)" >&2; exit 1; }
	$(SUDO) apt-get update -qq
	DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(1)
endef

$(CHROMIUM):
	$(call apt_install,chromium)

$(ESPEAK):
	$(call apt_install,espeak-ng)

$(VOICE_MARKERS) &:
	$(call apt_install,$(VOICE_PACKAGES))

# One pytest worker per core (pytest-xdist); a test file stays on one worker, so its module fixtures
# (the physics agreement runs, the fitted models) are computed once. Derived data a test needs is
# built once, by whichever worker needs it first (the other waits on its lock).
TEST_WORKERS ?= auto
test: setup browser espeak voices
	$(PY) -m pytest -q -m "not bench" -n $(TEST_WORKERS) --dist loadfile --durations=25 tests

bench: setup
	$(PY) -m cuebench.sim.workbench.bench --out reports/benchmarks.md

report: setup voices
	$(PY) -m cuebench.sim.workbench.report --out reports

# The same report with study 10's peer experiment and study 07's robustness experiment at their full sizes
# (cuebench.sim.loop.peer_experiments.SIZES, cuebench.sim.loop.robustness.SIZES; their own derived files, so
# `make report` afterwards reuses the small ones): over the 15-minute budget.
report-full: setup voices
	CUEBENCH_FULL=1 $(PY) -m cuebench.sim.workbench.report --out reports

# The README's Results section, generated from the last report (reports/run.json).
readme: setup
	$(PY) -m cuebench.sim.workbench.readme --report reports --readme README.md

# The README's picture of the report's front page (docs/front_page.png), from the last report.
screenshot: setup browser
	$(PY) -m cuebench.sim.workbench.browser --report reports/index.html --out docs/front_page.png

# Jupyter Lab on the loopback interface only, with its token (in the URL it prints). Jupyter refuses to
# run as root without --allow-root, and containers often run as root. tests/test_make_lab.py runs this.
LAB_PORT ?= 8888
LAB_FLAGS = --ip=127.0.0.1 --port=$(LAB_PORT) --no-browser $(if $(filter 0,$(shell id -u)),--allow-root)
lab: setup
	$(VENV)/bin/jupyter lab $(LAB_FLAGS) notebooks

clean:
	rm -rf reports/*.html reports/studies reports/logs reports/screenshots reports/run.json reports/summary.md reports/benchmarks.md data/processed/* .pytest_cache

distclean: clean
	rm -rf $(VENV)
