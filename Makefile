# trackrl — every entry point installs what it needs first (idempotent: a stamp file tracks pyproject.toml).
PY      ?= python3
VENV    ?= .venv
# On this project's CPU machines a local CPU wheel of torch 2.13.0 exists; elsewhere set TORCH_SPEC
# (e.g. TORCH_SPEC='torch --index-url https://download.pytorch.org/whl/cu128') or pre-install torch.
TORCH_SPEC ?= torch==2.13.0
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.trackrl-installed
# One torch thread on CPU (2 threads were 40x slower on the 2-core box); headless MuJoCo rendering
# through EGL (Mesa's software libEGL renders on a CPU box; MUJOCO_GL=osmesa needs libosmesa6).
export OMP_NUM_THREADS ?= 1
export MUJOCO_GL ?= egl

.PHONY: install test demo data predictor clean-outputs pictures

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q $(TORCH_SPEC)
	$(BIN)/python -m pip install -q -e '.[test,cluster]'
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest -q tests

# The main job on the embedded default (synthetic DexYCB-layout data, no download needed):
# stage 1 -> stage 2 (tiny predictor) -> a short PPO run (reward=ours, grasp_lift, allegro).
# Each stage is a cache hit when its artifact already exists.
demo: install
	$(BIN)/python -m data_pipeline
	$(BIN)/python -m predictor.train predictor=tiny
	$(BIN)/python -m trackrl.run scale=demo

# Stage 1 alone: human motion from the configured source (default: synthetic).
data: install
	$(BIN)/python -m data_pipeline $(ARGS)

# Stages 1-2 with the default configs (cache hits skip work).
predictor: install
	$(BIN)/python -m predictor.train $(ARGS)

clean-outputs:
	rm -rf outputs multirun

# Rendered pictures of the robots in their home pose (docs/robots/*.png; headless: EGL, see MUJOCO_GL above).
pictures: install
	$(BIN)/python -m envs.robots.render
