# The two commands of the README: `make demo` (the main job) and `make test`. Both set up first.
PY := .venv/bin/python
OUT ?= data/demos

.PHONY: setup demo test test-slow bench

setup:
	@bash scripts/setup.sh

demo: setup
	$(PY) -m demo_gen --task open_drawer,push_buttons --episodes 10 --out $(OUT)

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

bench: setup
	$(PY) scripts/bench_demo_gen.py
