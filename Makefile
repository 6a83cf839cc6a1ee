# pneumpc — the two README commands live here.
#   make reproduce   set up, then run the full reproduction report into results/
#   make test        set up, then run the whole test suite
# Each target creates its own virtual environment (.venv) on first use and
# re-installs only when pyproject.toml changes.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= results

.PHONY: test reproduce quick bench clean-venv

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	touch $(STAMP)

# the suite in two parts (tests/conftest.py): the parallel part on TEST_WORKERS processes, then the
# timing-sensitive `serial` tests alone; the second part runs even when the first fails
TEST_WORKERS ?= 2
test: $(STAMP)
	@rc=0; $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m 'not serial' --durations=25 || rc=$$?; \
	$(BIN)/python -m pytest -q -m serial --durations=15 || rc=$$?; \
	exit $$rc

reproduce: $(STAMP)
	$(BIN)/pneumpc reproduce --out $(OUT)

quick: $(STAMP)
	$(BIN)/pneumpc reproduce --quick --out $(OUT)-quick

bench: $(STAMP)
	$(BIN)/pneumpc bench --json

# SPEC 12 / issue 10: the built-in studies (docs/studies.md); each writes $(STUDY_OUT)/NAME/
# and resumes if run again; `make studies` runs them all, then draws the figures
STUDY_OUT ?= results-studies
FRONT_TRIALS ?= 80
STUDY_RUNS := study-payload study-mismatch-friction study-mismatch-rod-leak \
              study-mismatch-valve study-mismatch-pump study-duty-cycle study-duty-cycle-noleak \
              study-seeds study-duty-cycle-thermal
STUDY_FRONTS := study-front-dpc-nm3 study-front-dpc-nm5 study-front-vc-nm3
.PHONY: studies study-mismatch study-fronts study-figures $(STUDY_RUNS) $(STUDY_FRONTS)
studies: $(STUDY_RUNS) $(STUDY_FRONTS)
	$(MAKE) study-figures
study-mismatch: study-mismatch-friction study-mismatch-rod-leak study-mismatch-valve study-mismatch-pump
study-fronts: $(STUDY_FRONTS)
$(STUDY_RUNS): $(STAMP)
	$(BIN)/pneumpc study run studies/$(@:study-%=%).toml --out $(STUDY_OUT)/$(@:study-%=%) --quiet
$(STUDY_FRONTS): $(STAMP)
	$(BIN)/pneumpc study tune studies/$(@:study-%=%).toml --out $(STUDY_OUT)/$(@:study-%=%) \
		--trials $(FRONT_TRIALS) --quiet
study-figures: $(STAMP)
	$(BIN)/python studies/figures.py --results $(STUDY_OUT) --out docs/figures/studies

# SPEC 14: the baseline tuning studies (docs/baselines.md); each prints the chosen row
TUNE_BASELINES := tune-dpc-smc tune-vc-smc tune-dpc-pid tune-vc-pid tune-dpc-mpc tune-vc-mpc
.PHONY: tune-baselines $(TUNE_BASELINES)
tune-baselines: $(TUNE_BASELINES)
$(TUNE_BASELINES): $(STAMP)
	$(BIN)/pneumpc study run studies/$@.toml --out $(STUDY_OUT)/$@
	$(BIN)/python -m pneumpc.report.comparison choose $(STUDY_OUT)/$@

# issue 9: the fidelity study (docs/fidelity.md): five stages over the readings of the source,
# each scored against the rig's facts (SPEC 11) into results-fidelity/STAGE/fidelity.{csv,md}
FIDELITY_OUT ?= results-fidelity
FIDELITY_STAGES := fidelity fidelity-params fidelity-forms fidelity-final fidelity-tau
.PHONY: fidelity
fidelity: $(STAMP)
	for s in $(FIDELITY_STAGES); do \
		$(BIN)/pneumpc study run studies/$$s.toml --out $(FIDELITY_OUT)/$$s --quiet && \
		$(BIN)/pneumpc study fidelity $(FIDELITY_OUT)/$$s || exit 1; \
	done

# SPEC 16 / issue 16: the twin's calibration on the published short tests (docs/fidelity.md):
# stage 1 the motor from the source's fit table, stage 2 Optuna over the other levers;
# resumable, writes $(CALIBRATE_OUT)/{motor.csv,trials.parquet,best.toml,ablation.csv}
CALIBRATE_OUT ?= results-calibrate
CALIBRATE_TRIALS ?= 140
.PHONY: calibrate
calibrate: $(STAMP)
	$(BIN)/pneumpc study calibrate studies/calibrate.toml --out $(CALIBRATE_OUT) \
		--trials $(CALIBRATE_TRIALS) --from-variant rig-0.2

clean-venv:
	rm -rf $(VENV)
