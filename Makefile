# sdfrecon — the two commands: `make run` (set up + main job) and `make test` (set up + tests).
PY := .venv/bin/python
SETUP_STAMP := .venv/.installed

.PHONY: setup run render test bench bench-trace bench-points bench-volsdf bench-service serve clean help

help:
	@echo "make run          set up and reconstruct the synthetic torus by VolSDF volume rendering (a few minutes)"
	@echo "make render       sphere-trace the torus (seconds)"
	@echo "make test         set up and run the test suite"
	@echo "make bench        all benchmarks (tables + JSON in benchmarks/results/)"
	@echo "make bench-trace  sphere-tracing benchmark: accelerated vs brute force"
	@echo "make bench-points neural SDF from points: error vs training time, assignment vs default recipe"
	@echo "make bench-volsdf volume rendering (lego 128², synthetic torus): error vs time, assignment vs default (~50 min)"
	@echo "make serve        results service on http://127.0.0.1:8000/ (PORT=..., RUNS=...)"
	@echo "make bench-service  load benchmark of the results service (500 runs, 2000 requests)"

setup:
	@bash scripts/setup.sh

run: setup
	$(PY) -m sdfrecon +experiment=demo

render: setup
	$(PY) -m sdfrecon task=render scene=torus

test: setup
	$(PY) -m pytest -q -p no:cacheprovider

bench: bench-trace bench-points bench-volsdf bench-service

bench-trace: setup
	$(PY) benchmarks/bench_trace.py --out benchmarks/results/trace.json

bench-points: setup
	$(PY) benchmarks/bench_points.py --out benchmarks/results/points.json

bench-volsdf: setup
	$(PY) benchmarks/bench_volsdf.py --out benchmarks/results/volsdf.json

RUNS ?= runs
PORT ?= 8000
serve: setup
	$(PY) -m service --runs $(RUNS) --host 127.0.0.1 --port $(PORT)

bench-service: setup
	$(PY) benchmarks/bench_service.py --out benchmarks/results/service.json

clean:
	rm -rf runs/render runs/fit_points runs/fit_images runs/sweeps runs/failed .pytest_cache
