# The two commands of the README: `make demo` and `make test` (both set up .venv first).
.PHONY: demo test setup setup-test benchmark clean

setup:
	tools/setup.sh

setup-test:
	tools/setup.sh test

# Recognise the shipped sample (Face Research Lab London Set, CC BY 4.0) and write every step image.
demo: setup
	.venv/bin/emrec -v recognize --steps out/steps
	@echo "step images: out/steps/sample_london_happy/"

test: setup-test
	.venv/bin/python -m pytest -q

benchmark: setup
	.venv/bin/python benchmarks/bench_core.py

clean:
	rm -rf out .pytest_cache
