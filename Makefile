# dgmp-book: `make book` builds the executed book, `make test` runs the test suite.
# Both create .venv from environment.lock when it is missing or older than the lock.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# QUICK=1 runs every notebook with its small-budget parameters (local previews only).
QUICK ?= 0
# ENGINE=reference runs the chapters that have an ENGINE parameter (4 to 7) on the NumPy/SciPy engine.
ENGINE ?= fast
NB_TIMEOUT ?= 5400
# `make bench` prints a benchmark of dgmp.study.bench: plan (default), learn, collision, sugar or judge.
BENCH ?= plan
# One BLAS thread per process: on 2 shared cores, threaded BLAS in small matrix products
# (weighted DTW, batched kinematics) is several times slower, and experiments run in parallel.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: book test lock clean bench

$(STAMP): environment.lock pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes -r environment.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 > /dev/null
	@touch $(STAMP)

book: $(STAMP)
	$(BIN)/python -m dgmp.study.book --quick $(QUICK) --engine $(ENGINE) --timeout $(NB_TIMEOUT)

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m dgmp.study.bench $(BENCH)

lock:
	$(BIN)/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras \
	  --no-emit-index-url --no-emit-find-links \
	  --extra book --extra test --extra dev --output-file environment.lock pyproject.toml

clean:
	rm -rf _build .pytest_cache
