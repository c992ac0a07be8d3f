# `make test` and `make run` work from a fresh clone: they create .venv when missing,
# install the project into it, then test or run. torch is installed first and pinned,
# so pip takes the CPU build instead of downloading a CUDA one.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
CONFIG ?= configs/default.toml
ARGS   ?=

# numpy's OpenBLAS threads fight torch's OpenMP threads on few cores (agents/README.md).
export OPENBLAS_NUM_THREADS ?= 1

# `make net-lab`: the services in network namespaces behind shaped, lossy links, one
# partitioned and healed (as root; docs/NETWORK.md). NETLAB_ARGS replaces the plan.
NETLAB_ARGS ?= --config configs/smoke.toml --sims 2 --rate 100mbit --loss 1 --window 60 \
	--fault partition:sim0@10+30

.PHONY: install test run lint bench clean net-lab

# The network lab (tests/deploy/test_netlab.py, `make net-lab`) drops packets with nftables,
# which a fresh Debian machine may lack: installed here when we are root with apt; elsewhere
# the lab's test fails with one line naming what is missing.
$(STAMP): pyproject.toml
	command -v nft >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
		&& apt-get install -y -q nftables >/dev/null; } || echo "make: nft not installed; the network lab's test will say so"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

run: $(STAMP)
	$(VENV)/bin/hddpg up $(CONFIG) $(ARGS)

net-lab: $(STAMP)
	$(PY) -m deploy.netlab run $(NETLAB_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy  # strict on the packages pyproject's [tool.mypy] files names

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
