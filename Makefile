# The two commands of the README: `make demo` (the main job) and `make test`. Both set up first.
PY := .venv/bin/python
OUT ?= runs/pipeline

.PHONY: setup demo demo-shipped test test-slow lint bench datasets reproduce-open-drawer multitask18-stage multitask18-eval reproduce-multitask18

setup:
	@bash scripts/setup.sh

# The shipped checkpoint that `make demo` evaluates first (on the tasks it was trained on), beside expert and noop.
CKPT ?= checkpoints/multitask3.pt
demo: setup
	$(PY) scripts/pipeline.py --out $(OUT) --ckpt $(CKPT)

# Only the first step of `make demo`: the shipped checkpoint beside expert and noop (no demos, no training).
demo-shipped: setup
	$(PY) scripts/pipeline.py --out $(OUT) --ckpt $(CKPT) --shipped-only

# Two pytest workers, each test file on one worker (its fixtures are built once); TEST_WORKERS=0 runs serially.
TEST_WORKERS ?= 2
test: setup
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-slow: setup
	$(PY) -m pytest -q -m slow

# ruff, configured in pyproject.toml ([tool.ruff]): pyflakes, pycodestyle (120 columns), import order.
lint: setup
	$(PY) -m ruff check .

bench: setup
	$(PY) scripts/bench_demo_gen.py --seeds 100 --cli-demos 100
	$(PY) scripts/bench_eval.py --episodes 25
	$(PY) scripts/bench_model.py $(if $(wildcard $(DATA)/demos/turn_tap/settings.json),--dataset $(DATA)/demos/turn_tap)  # real clouds when made

# The 18 tasks' datasets: 100 training demos each (seeds from 0, each variation drawn from its seed, as
# PerAct's) and 20 held-out demos each (seeds from 500,000). Resumable: run it again after an interruption.
DATA ?= data
WORKERS ?= 2
datasets: setup
	$(PY) -m demo_gen --task all --episodes 100 --out $(DATA)/demos --workers $(WORKERS)
	$(PY) -m demo_gen --task all --episodes 20 --seed-start 500000 --out $(DATA)/val --workers $(WORKERS)

# docs/RESULTS.md, open_drawer: 100 demos (+20 held out) -> the cpu2h recipe up to the shipped step (STEP; a
# partial run resumes) -> success along the run -> the exported checkpoint -> its 25 test episodes, then the
# shipped checkpoint's 25, side by side. Everything it writes goes under runs/ (and the demos under data/):
# checkpoints/ and docs/results/ are only read. ~40 min on 2 cores, plus the shipped checkpoint's evaluation.
# The numbers match the shipped table statistically, not bit for bit (threaded CPU kernels).
OD_RUN ?= runs/od_cpu2h
OD_EVAL ?= runs/eval/open_drawer
STEP ?= 300
reproduce-open-drawer: setup
	$(PY) -m demo_gen --task open_drawer --episodes 100 --out data/demos --workers 2
	$(PY) -m demo_gen --task open_drawer --episodes 20 --seed-start 500000 --out data/val --workers 2
	[ -f $(OD_RUN)/step_$(STEP).pt ] || $(PY) -m polarnet_ms.train --preset cpu2h --datasets data/demos/open_drawer \
		--val-datasets data/val/open_drawer --out $(OD_RUN) --stop-after $(STEP) $$([ -f $(OD_RUN)/last.pt ] && echo --resume)
	$(PY) scripts/training_curve.py --run $(OD_RUN) --tasks open_drawer --episodes 25 --every 100 \
		--png $(OD_RUN)/open_drawer.png
	$(PY) -m polarnet_ms.export --ckpt $(OD_RUN)/step_$(STEP).pt --out $(OD_RUN)/open_drawer.pt
	$(PY) -m eval.mtmv --ckpt $(OD_RUN)/open_drawer.pt --tasks open_drawer --episodes 25 --out $(OD_EVAL)-reproduced
	$(PY) -m eval.mtmv --ckpt checkpoints/open_drawer.pt --tasks open_drawer --episodes 25 --out $(OD_EVAL)-shipped
	$(PY) -m eval.compare $(OD_EVAL)-shipped $(OD_EVAL)-reproduced --labels shipped,reproduced
	@echo "success along the run: $(OD_RUN)/open_drawer.png (the shipped one: docs/results/open_drawer.png)"

# docs/RESULTS.md, the 18-task model. multitask18-stage: one stage of at most 2.4 h of the mt18 recipe, then its
# export to MT18_CKPT (the shipped checkpoints/multitask18.pt: commit it). A stage resumes the run directory when
# it survived, continues the exported checkpoint's schedule on a fresh machine, and otherwise starts from
# checkpoints/multitask3.pt. reproduce-multitask18: the whole recipe again, stage after stage until the schedule's
# end, step 3,300 (~6 stages on a 2-core AVX2-only CPU), into runs/ only, then its 25 test episodes per task in both collision
# modes beside the shipped checkpoint's. multitask18-eval: the shipped checkpoint's table.
MT18_RUN ?= runs/mt18
MT18_CKPT ?= checkpoints/multitask18.pt
MT18_EVAL ?= runs/eval/multitask18
MT18_REPRO ?= runs/mt18-reproduced
MT18_DATA = --datasets $(DATA)/demos/* --val-datasets $(DATA)/val/* --out $(MT18_RUN) --preset mt18  # globbed when run
multitask18-stage: datasets
	@if [ -f $(MT18_RUN)/last.pt ]; then set -x; $(PY) -m polarnet_ms.train --out $(MT18_RUN) --resume; \
	elif [ -f $(MT18_CKPT) ]; then set -x; \
		$(PY) -m polarnet_ms.train $(MT18_DATA) --init $(MT18_CKPT) --init-continue; \
	else set -x; $(PY) -m polarnet_ms.train $(MT18_DATA) --init checkpoints/multitask3.pt; fi
	$(PY) -m polarnet_ms.export --ckpt $(MT18_RUN)/last.pt --out $(MT18_CKPT)

# the 25 test episodes of every task in both collision modes: CKPT_18's table (EVAL_18: where it goes)
CKPT_18 ?= $(MT18_CKPT)
EVAL_18 ?= $(MT18_EVAL)
multitask18-eval: setup
	$(PY) -m eval.mtmv --ckpt $(CKPT_18) --tasks all --episodes 25 --workers $(WORKERS) --collisions ignore \
		--out $(EVAL_18)-ignore
	$(PY) -m eval.mtmv --ckpt $(CKPT_18) --tasks all --episodes 25 --workers $(WORKERS) --collisions check \
		--out $(EVAL_18)-check
	$(PY) -m eval.compare $(EVAL_18)-ignore $(EVAL_18)-check --label ignore --label check

reproduce-multitask18: datasets
	until [ -f $(MT18_REPRO)/last.pt ] && $(PY) scripts/run_finished.py $(MT18_REPRO)/last.pt; do \
		$(MAKE) multitask18-stage MT18_RUN=$(MT18_REPRO) MT18_CKPT=$(MT18_REPRO)/multitask18.pt || exit 1; done
	$(MAKE) multitask18-eval CKPT_18=$(MT18_REPRO)/multitask18.pt EVAL_18=$(MT18_REPRO)/eval
	$(MAKE) multitask18-eval
	$(PY) -m eval.compare $(MT18_EVAL)-ignore $(MT18_REPRO)/eval-ignore --label shipped --label reproduced
