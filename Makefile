# The two commands of the README: `make demo` and `make test`. Both set everything up first.
.PHONY: setup demo test lint bench

setup:
	bash scripts/setup.sh

demo: setup
	bash scripts/demo.sh

test: setup
	.venv/bin/ruff check graspctl tests benchmarks scripts
	.venv/bin/ruff format --check graspctl tests benchmarks scripts
	.venv/bin/mypy graspctl
	OMP_NUM_THREADS=1 .venv/bin/python -m pytest -n 2  # two workers on two cores, each one thread

bench: setup
	.venv/bin/python benchmarks/io.py
