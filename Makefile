# rovlib: two commands do all the set-up (see README.md). Each target's first line here is what
# make help prints; the lines below it say more.
#   make reproduce   every notebook at full size, figures/ regenerated, two notebooks at a time
#                    (creates .venv if needed and installs the pinned environment); notebook 07 flies
#                    seed 0 of its campaign (SEEDS=5 for all five seeds: several hours); a kernel
#                    that stops answering or a cell that stops moving fails it within minutes
#   make campaign    the campaign: rovlib's six columns x 5 seeds, each ORB-SLAM3 column x 3
#                    (results/campaign.py: many hours on two cores, resumable; CAMPAIGN_ARGS passes
#                    options on), published into results/, then notebook 07 at five seeds
#   make test        ruff, then pytest over tests/ and nbval over notebooks/: what CI runs
#                    the same set-up, the notebooks reduced (ROVLIB_QUICK); prints the 15 slowest tests
#   make test-fast   ruff and the quick tests only (not slow, notebook, peer or browser): < 2 min
#                    the same set-up without the peer's environment or the browser (docs/testing.md)
#   make check-figures  after make reproduce: do the redrawn figures/ equal the committed ones?
#   make check-results  which file under results/ was made by other code (stale) or says not
#                    (unstamped); status 1 if any: not part of make test (docs/reproducing.md)
#   make republish   every file of results/ written again at this code, study by study
#                    (results/republish.py: the campaign and every study, hours; a step already
#                    fresh is skipped, so it resumes; REPUBLISH_ARGS passes options on)
#   make lab         JupyterLab on the same environment
#   make peers       .venv-peers: the ORB-SLAM3 peer's own environment (GPL-3.0, peers/orbslam3/)
#                    make test and make reproduce build it too, and go on without it if it cannot be
#                    built (no network, another platform): the peer's tests then skip, saying why
#   make browser     Debian's chromium and chromium-driver for the browser test of notebook 05
#                    (apt-get, as root); make test runs it and goes on without them if they cannot be
#                    installed (not root, no apt-get, no network): that test then skips, saying why
#   make mutation    mutation testing of the sampled mutants (about an hour, one process)
#                    the same set-up plus the `mutation` extra, then mutation/run.py; not in make test
#   make lock        after changing pyproject.toml's dependencies: rebuild .venv, rewrite the lock
#   make clean       remove .venv, .venv-peers and build/
#   make help        this list, one line a target

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
MUTATION_STAMP := $(VENV)/.mutation-stamp
PIP    := $(BIN)/python -m pip --disable-pip-version-check --quiet
PEERS_VENV  := .venv-peers
PEERS_LOCK  := peers/orbslam3/requirements.lock
PEERS_STAMP := $(PEERS_VENV)/.installed-stamp

.PHONY: test test-fast help reproduce executed-notebooks campaign check-figures check-results republish lab \
        mutation lock clean peers browser FORCE

$(BIN)/python:
	@$(PYTHON) -c 'import sys; v = sys.version_info[:2]; sys.exit(0 if v == (3, 11) else "rovlib pins its environment for Python 3.11, but $(PYTHON) is %d.%d: run make PYTHON=python3.11 ..." % v)'
	$(PYTHON) -m venv $(VENV)

# Reinstalls only when the project's dependencies change, so a second run starts at once.
$(STAMP): pyproject.toml requirements.lock | $(BIN)/python
	$(PIP) install -c requirements.lock pip setuptools wheel
	$(PIP) install -c requirements.lock --no-build-isolation -e '.[notebooks,test]'
	@touch $@

# The peer's environment, reinstalled only when its lock changes. A failed build leaves no stamp
# (so the next make tries again), prints one line and does not stop make test / make reproduce.
$(PEERS_STAMP): $(PEERS_LOCK)
	@{ $(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
	   && { [ -x $(PEERS_VENV)/bin/python ] || $(PYTHON) -m venv $(PEERS_VENV); } \
	   && $(PEERS_VENV)/bin/python -m pip --disable-pip-version-check --quiet install -r $(PEERS_LOCK) \
	   && $(PEERS_VENV)/bin/python -c 'import pyorbslam3, cv2, numpy' \
	   && touch $@; } >$(PEERS_VENV).log 2>&1 \
	|| echo "ORB-SLAM3 peer not installed (needs Python 3.11 on Linux x86_64 and PyPI; see $(PEERS_VENV).log): its tests will skip"

peers: $(PEERS_STAMP)

# The browser for tests/test_notebook_sliders_browser.py: Debian's chromium with its own chromedriver
# (same source package, same version; tested with 150.0.7871.100-1~deb12u1 on Debian 12). Nothing to do
# once both are there; otherwise root installs them with apt-get (output in build/browser.log), and
# anyone else gets one line saying why the test will skip. Never fails make test.
CHROMIUM     := /usr/bin/chromium
CHROMEDRIVER := /usr/bin/chromedriver
BROWSER_LOG  := build/browser.log
BROWSER_PACKAGES := chromium chromium-driver
APT_GET      := DEBIAN_FRONTEND=noninteractive apt-get -q -y -o Dpkg::Use-Pty=0 \
                -o Acquire::http::Timeout=30 -o Acquire::Retries=1
browser:
	@if [ -x $(CHROMIUM) ] && [ -x $(CHROMEDRIVER) ]; then :; \
	elif [ "$$(id -u)" != 0 ]; then \
	  echo "browser test will skip: $(CHROMIUM) or $(CHROMEDRIVER) missing and not root (as root: make browser, or apt-get install chromium chromium-driver)"; \
	elif ! command -v apt-get >/dev/null 2>&1; then \
	  echo "browser test will skip: $(CHROMIUM) or $(CHROMEDRIVER) missing and no apt-get to install chromium and chromium-driver"; \
	else \
	  mkdir -p build; \
	  { $(APT_GET) install --no-install-recommends $(BROWSER_PACKAGES) \
	    || { $(APT_GET) update && $(APT_GET) install --no-install-recommends $(BROWSER_PACKAGES); }; \
	  } >$(BROWSER_LOG) 2>&1; \
	  if [ -x $(CHROMIUM) ] && [ -x $(CHROMEDRIVER) ]; then \
	    echo "installed $$(dpkg-query -W -f='$${Package} $${Version}  ' chromium chromium-driver)(log: $(BROWSER_LOG))"; \
	  else \
	    echo "browser test will skip: apt-get could not install chromium and chromium-driver (no network or no such package? see $(BROWSER_LOG))"; \
	  fi; \
	fi

# ruff first ([tool.ruff] in pyproject.toml): a finding stops make test with ruff's own message.
RUFF := $(BIN)/ruff check rovlib tests benchmarks results docs mutation peers
# The tests see reduced notebooks, no tqdm bars, and draw their figures into build/test-figures/.
TEST_ENV := ROVLIB_QUICK=1 TQDM_DISABLE=1 ROVLIB_FIGURES=$(CURDIR)/build/test-figures

# On both cores (pytest-xdist), a test file to a worker, the longest files first (tests/conftest.py,
# LONGEST_FIRST; --no-loadscope-reorder keeps its order): a notebook's cells share one kernel, and a
# file's tests share its fixtures (865 tests: pytest 15 min 12 s in one process, 7 min 21 s in two).
test: $(STAMP) $(PEERS_STAMP) browser
	$(RUFF)
	$(TEST_ENV) $(BIN)/python -m pytest tests/ notebooks/ --nbval-lax --nbval-current-env \
	  -p no:cacheprovider -n 2 --dist loadfile --no-loadscope-reorder --durations=15

# The tests that need none of what make test sets up beyond .venv, and are quick: the markers are
# set by tests/conftest.py and notebooks/conftest.py, slow is written on the tests (docs/testing.md).
FAST := not slow and not notebook and not peer and not browser
test-fast: $(STAMP)
	$(RUFF)
	$(TEST_ENV) $(BIN)/python -m pytest tests/ -m "$(FAST)" -p no:cacheprovider -n 2 --dist loadfile --no-loadscope-reorder

# The header's "#   make NAME   what" lines, one a target (not the default goal: that stays first).
help:
	@awk '/^[^#]/ { exit } /^#   make / { name = $$3; sub(/^#   make [^ ]+ +/, ""); \
	  printf "make %-15s %s\n", name, $$0 }' $(firstword $(MAKEFILE_LIST))

# A notebook run at full size into build/executed/ (a cell may take hours: notebook 07's campaign),
# watched cell by cell (rovlib/studies/notebook_runner.py): a kernel idle without a cell's reply,
# or not taking the cell up, for REPLY_LIMIT s is run again once in a new kernel, then fails; a
# cell with no output and no CPU (in the kernel or its workers) for STALL_LIMIT s fails the run.
REPLY_LIMIT ?= 120
STALL_LIMIT ?= 600
EXECUTE := $(BIN)/python -m rovlib.studies.notebook_runner --output-dir build/executed \
           --reply-limit $(REPLY_LIMIT) --stall-limit $(STALL_LIMIT) --cell-timeout 36000

# Notebook 07's seeds under make reproduce: seed 0 (its figures are seed 0's; its tables then have
# no intervals). Five seeds are several hours of closed-loop flights on two cores: make campaign.
SEEDS ?= 1

# make reproduce runs the notebooks in two lanes side by side, each in its order, so that both
# cores stay busy: most notebooks run on one core, notebook 07's campaign on all of them. Lane one
# is 05 then 07 (07 reads 05's stereo-fast flights from the result cache instead of flying them
# again), lane two the rest, the longest first.
LANE_ONE := 05_controller_tuning 07_comparison_methods
LANE_TWO := 08_operating_envelope 01_enhancement_and_detectors 04_velocity_estimation \
            06_live_loop 00_simulator 02_stereo_calibration 03_rig_geometry
EXECUTED := $(LANE_ONE:%=build/executed/%.ipynb) $(LANE_TWO:%=build/executed/%.ipynb)
ifneq ($(sort $(LANE_ONE:%=notebooks/%.ipynb) $(LANE_TWO:%=notebooks/%.ipynb)),$(sort $(wildcard notebooks/*.ipynb)))
$(error the Makefile's LANE_ONE and LANE_TWO do not list exactly the notebooks in notebooks/)
endif
# each notebook of a lane after the one before it (order-only: no file dependency)
lane = $(if $(word 2,$1),$(eval build/executed/$(word 2,$1).ipynb: | build/executed/$(word 1,$1).ipynb)$(call lane,$(wordlist 2,$(words $1),$1)))
$(call lane,$(LANE_ONE))
$(call lane,$(LANE_TWO))

reproduce: $(STAMP) $(PEERS_STAMP)
	@mkdir -p build/executed
	@touch build/reproduce.started
	@begun=$$(date +%s); \
	$(MAKE) --no-print-directory -j2 executed-notebooks SEEDS=$(SEEDS) || exit 1; \
	echo "every notebook in $$(( $$(date +%s) - begun )) s; figures regenerated in figures/, executed notebooks in build/executed/"

executed-notebooks: $(EXECUTED)

# Each notebook's own output in build/executed/NAME.log (shown if it fails): the screen keeps one
# line as each starts and one as it ends, whichever ran beside it.
build/executed/%.ipynb: notebooks/%.ipynb FORCE
	@start=$$(date +%s); echo "$$(date +%H:%M:%S) $< started"; \
	if ROVLIB_SEEDS=$(SEEDS) $(EXECUTE) $< >build/executed/$*.log 2>&1; then \
	  echo "$$(date +%H:%M:%S) $< done in $$(( $$(date +%s) - start )) s"; \
	else tail -n 40 build/executed/$*.log; echo "$< failed (build/executed/$*.log)"; exit 1; fi

FORCE:

# The campaign is flown by results/campaign.py (resumable: the same command flies only what is
# missing), not inside a notebook cell; notebook 07 then shows it from the result cache.
campaign: $(STAMP) $(PEERS_STAMP)
	@mkdir -p build/executed
	$(BIN)/python results/campaign.py $(CAMPAIGN_ARGS)
	ROVLIB_SEEDS=5 $(EXECUTE) notebooks/07_comparison_methods.ipynb
	@echo "campaign flown and published (results/campaign.json); notebook 07 at five seeds: build/executed/07_comparison_methods.ipynb"

# Pixel-wise against git HEAD; figures whose content is a timing are exempt (rovlib/studies/figures_check.py).
check-figures: $(STAMP)
	$(BIN)/python -m rovlib.studies.figures_check --redrawn-since build/reproduce.started

# Every result file's code stamp against code_version() (rovlib/studies/results_check.py). Apart
# from make test: a result stays stale until its campaign is flown again, which takes hours.
check-results: $(STAMP)
	$(BIN)/python -m rovlib.studies.results_check

# Every study's command that writes results/, in turn (results/republish.py); a step whose files
# check-results finds fresh is skipped, so the same command resumes after a stop.
republish: $(STAMP) $(PEERS_STAMP)
	$(BIN)/python results/republish.py $(REPUBLISH_ARGS)

lab: $(STAMP)
	$(BIN)/jupyter lab --notebook-dir=notebooks

$(MUTATION_STAMP): $(STAMP)
	$(PIP) install -c requirements.lock --no-build-isolation -e '.[notebooks,test,mutation]'
	@touch $@

# The fixed sample of mutation/sample.txt against each module's tests (docs/testing.md, "Test strength").
# MUTATION_ARGS passes options on, e.g. make mutation MUTATION_ARGS='--modules filters --label after'
mutation: $(MUTATION_STAMP)
	$(BIN)/python mutation/run.py run $(MUTATION_ARGS)

# After changing dependencies in pyproject.toml: rebuild .venv from it, then record what was tested.
lock: | $(BIN)/python
	$(PIP) install --upgrade pip setuptools wheel
	$(PIP) install -e '.[notebooks,test,mutation]'
	{ echo "# Exact versions tested with Python 3.11 on Linux x86_64 (pip freeze --all of .venv, rovlib excluded)."; \
	  echo "# The Makefile installs with this as a constraints file. Regenerate with: make lock"; \
	  $(BIN)/python -m pip freeze --all --exclude-editable | grep -iv '^rovlib'; } > requirements.lock
	@touch $(STAMP)

clean:
	rm -rf $(VENV) $(PEERS_VENV) $(PEERS_VENV).log build
