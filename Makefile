# The two commands of the README: `make demo` (the main job) and `make test`. Both set up first.
PY := .venv/bin/python
OUT ?= runs/pipeline

.PHONY: setup demo test test-slow bench

setup:
	@bash scripts/setup.sh

demo: setup
	$(PY) scripts/pipeline.py --out $(OUT)

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

bench: setup
	$(PY) scripts/bench_demo_gen.py --seeds 100 --cli-demos 100
	$(PY) scripts/bench_eval.py --episodes 25
	$(PY) scripts/bench_model.py
