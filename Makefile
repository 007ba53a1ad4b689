# The commands a newcomer types. Each builds the virtual environment on first use.
#   make demo   train CAID on protoss_5_vs_5 for a minute, print its learning curve, save the model
#   make gifs   roll out every physics task, protoss_5_vs_5 and traffic_grid3x4, write GIFs to outputs/
#   make test   lint (ruff check, ruff format --check) and run the test suite
VENV ?= .venv
PYTHON ?= python3
# CI pins the CPU build that lies on its machine; elsewhere pip picks your usual torch.
TORCH_SPEC ?= torch>=2.2
# ray: tests/caid_algo/test_sweep.py runs sweeps on a local Ray; docs: tests/test_docs_site.py builds the site
# benchmarl: tests/cmarl_envs/test_interop_benchmarl.py; BenchMARL itself is installed --no-deps (see pyproject.toml)
EXTRAS ?= dev,bench,ray,docs,interop,benchmarl
BENCHMARL_SPEC ?= benchmarl==1.5.2
PY := $(VENV)/bin/python

.PHONY: demo gifs test lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	$(if $(findstring benchmarl,$(EXTRAS)),$(PY) -m pip install --quiet --no-deps "$(BENCHMARL_SPEC)")
	touch $@

demo: $(VENV)/.installed
	mkdir -p outputs
	$(PY) examples/train_caid.py --save outputs/caid_protoss_5_vs_5.zip

gifs: $(VENV)/.installed
	$(PY) examples/render_gif.py --all

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(PY) -m pytest -q

bench: $(VENV)/.installed
	$(PY) benchmarks/physics_throughput.py

clean:
	rm -rf $(VENV) outputs .pytest_cache .ruff_cache
