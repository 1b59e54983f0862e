# Two entry points (see README): `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-kernels bench clean clean-numba

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m pmuse_opt.demo

test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -q -n 2

# The compiled kernels' tests once more for another CPU (numba's generic x86-64 target, no
# FMA) with bounds checking on, in a cache directory of their own: an out-of-bounds index in
# the unsigned-index kernels fails loudly instead of corrupting memory.  CI runs it.
KERNEL_TESTS := tests/test_model_kernels.py tests/test_quadratic.py tests/solvers/test_block_ldl.py tests/test_selinv.py \
                tests/test_chordal.py tests/test_tracking.py tests/test_tracking_linearization.py \
                tests/test_tracking_split.py tests/test_tracking_common_mode.py \
                tests/solvers/test_warm_start.py \
                tests/solvers/test_linalg.py tests/solvers/test_frames.py \
                tests/scenarios/test_frame_speedpath.py tests/monitor/test_procedure_fastpath.py
test-kernels: $(STAMP)
	rm -rf .numba-generic
	NUMBA_CPU_NAME=generic NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=$(CURDIR)/.numba-generic \
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 \
	$(PY) -m pytest -q -p no:cacheprovider $(KERNEL_TESTS)

bench: $(STAMP)
	$(PY) -m pip install --quiet -e ".[bench]"
	@echo "benchmarks: run e.g. $(PY) benchmarks/model_build.py"

# numba invalidates a cached kernel only when its own file changes, not when a kernel of
# another file that it calls does (frame_kernels.py calls step_kernels.py and linalg/dense.py):
# after editing a kernel, drop the caches
clean-numba:
	find pmuse_opt -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-numba
	rm -rf $(VENV) .pytest_cache .numba-generic
