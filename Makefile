# Two commands do all the set-up on a fresh machine:
#   make demo   create .venv, install janssen, fit the bundled default dataset
#   make test   create .venv with the dev extras, run the test suite
# PyMC 6 needs Python >= 3.12; .python-version selects it under pyenv.

VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= demo-output

# First Python >= 3.12 found: an explicit python3.12/3.13, pyenv's, or python3.
BOOTSTRAP_PYTHON ?= $(shell for p in python3.12 python3.13 \
	"$$(pyenv which python 2>/dev/null)" python3; do \
	  command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null \
	  && { command -v $$p; break; }; done)

.PHONY: demo test test-slow test-ci-slow notebooks benchmark sbc docs clean

$(VENV)/.stamp-base: pyproject.toml
	@test -n "$(BOOTSTRAP_PYTHON)" || { echo "error: need Python >= 3.12 (pyenv install 3.12)"; exit 2; }
	$(BOOTSTRAP_PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $@

$(VENV)/.stamp-dev: $(VENV)/.stamp-base
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

demo: $(VENV)/.stamp-base
	$(VENV)/bin/janssen fit --out $(OUT)

test: $(VENV)/.stamp-dev
	$(PY) -m pytest

test-slow: $(VENV)/.stamp-dev
	$(PY) -m pytest -m slow

# The slow tests CI runs (.ci/run), so that the whole CI stays under 45 min on two
# cores: every scene's full SBC (2.6 min warm for the four beside tripod and column,
# which took ~16 min when they were left out), the stick-slip and tripod misfit-rate
# studies, and one of each other kind. Two slow tests outside this list had failed
# unseen (a study that could not simulate, a seed whose premise had gone). Left to
# `make test-slow`: the full gap confusion matrix (~10 min), the misfit-rate study of
# the other scenes, nutpie (an optional extra) and the two xfail stability cases.
# The full SBCs run 200 simulations each (test_full_sbc's docstring says why).
# pytest exits 4 if a name below no longer matches a test (5 if none runs): CI fails.
CI_SLOW := \
	tests/inference/validation/test_calibration.py::test_full_sbc \
	tests/inference/test_fit_recovery.py::test_joint_fit_full_budget \
	tests/inference/gap/test_gap.py::test_five_decades_at_low_noise_separate_K_from_mu \
	tests/inference/gap/test_gap_loo.py::test_study_seed_that_crashed_now_runs \
	tests/models/test_slider_stickslip.py::test_recovery_of_mu_s0_and_beta_s_at_two_stiffnesses \
	tests/inference/validation/test_stability.py::test_stick_times_from_a_tenth_of_a_second_to_1e5_s \
	tests/inference/pooling/test_pooling_fit.py::test_spring_slider_runs_pool_mu_s0_slider \
	tests/inference/gap/test_gap_pool.py::test_command_line_json_holds_the_pooling_block \
	tests/inference/gap/test_gap_pool.py::test_pooled_levels_remove_a_false_gap \
	"tests/inference/test_adequacy.py::test_misfit_is_rare_on_data_simulated_from_each_scene[tripod]" \
	"tests/inference/test_adequacy.py::test_misfit_is_rare_on_data_simulated_from_each_scene[stickslip]"

test-ci-slow: $(VENV)/.stamp-dev
	$(PY) -m pytest -m slow $(CI_SLOW)

# Error against run time of every engine on every scene (about 8 min).
benchmark: $(VENV)/.stamp-base
	$(VENV)/bin/janssen benchmark --out benchmark-output

# Full simulation-based calibration of every scene (about 20 min on two cores).
sbc: $(VENV)/.stamp-base
	for s in tripod column slider static_janssen static stickslip; do \
	  $(VENV)/bin/janssen sbc $$s --sims 100 --workers 2 --out sbc-output/$$s || exit 1; done

# Execute the notebooks with full draws into notebook-output/ (executed .ipynb + PNGs).
NOTEBOOK_DRAWS ?= 1000
notebooks: $(VENV)/.stamp-dev
	$(PY) notebooks/run.py --draws $(NOTEBOOK_DRAWS) --jobs 2 --out notebook-output

$(VENV)/.stamp-docs: $(VENV)/.stamp-base
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $@

# The documentation site into docs/_build/html/, offline, with warnings as errors (a
# broken cross-reference or a docstring that does not parse fails the build). The pages
# generated from the code, and the executed notebooks (the test suite's copies, or run
# here when they are absent or stale): docs/_ext/janssen_pages.py.
docs: $(VENV)/.stamp-docs
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html

clean:
	rm -rf $(VENV) $(OUT) notebook-output benchmark-output sbc-output
