# sdfrecon — the two commands: `make run` (set up + main job) and `make test` (set up + tests).
PY := .venv/bin/python
SETUP_STAMP := .venv/.installed

.PHONY: setup run render test status stress sweeps-quick bench bench-quick bench-trace bench-points bench-volsdf bench-hashgrid bench-skips bench-service bench-geometry bench-layouts bench-robust bench-threads bench-disk bench-sweep bench-export bench-photos bench-peer bench-profile bench-supervised bench-scans bench-scans-sweep sweep-views test-bench test-cluster serve clean help

help:
	@echo "make run          set up and reconstruct the synthetic torus by VolSDF volume rendering (a few minutes)"
	@echo "make render       sphere-trace the torus (seconds)"
	@echo "make test         set up and run the test suite"
	@echo "make test-bench   the benchmark scripts end to end at tiny sizes (not in make test; CI runs it, ~3 min)"
	@echo "make test-cluster the Ray tests (not in make test; CI runs it): a local instance, loopback clusters, a node killed mid-sweep (~3 min)"
	@echo "make stress       long stress cases: properties, extreme training, CLI fuzz, kills (~25 min)"
	@echo "make sweeps-quick the four sweeps (beta, s, views, density) on torus + lego, quick profile (~40 min)"
	@echo "make status       where the runs of a sweep stand, from their records (DIR=runs/sweeps/<name>/<time>)"
	@echo "make bench        all benchmarks (tables + JSON in benchmarks/results/, BENCHMARKS.md; ~4.5 h)"
	@echo "make bench-quick  every benchmark at a small size (~3 min, benchmarks/results/quick/)"
	@echo "make bench-skips  what each volume-rendering skip buys on lego (render and step time, fidelity)"
	@echo "make bench-trace  sphere-tracing benchmark: accelerated vs brute force"
	@echo "make bench-points neural SDF from points: error vs training time, assignment vs default recipe"
	@echo "make bench-volsdf volume rendering (lego 128², torus from 100 views): error vs time, assignment vs default (~31 min)"
	@echo "make bench-geometry surfaces from VTK views of meshes (cow, hex nut, thin plane) + torus, and from points on them: error vs time"
	@echo "make bench-scans  surfaces from simulated depth scans (6 sensors, noise 0.2%, with and without origins, one ablation per use of them) of the same meshes (~60 min)"
	@echo "make bench-scans-sweep  the scans' 6/12 views x 0.1/0.3% noise, and the 5 dev shapes the scan fit was tuned on (~50 min)"
	@echo "make bench-layouts the cow's views in the Blender, DTU, nerfstudio, COLMAP layouts: one surface in each world (~25 min)"
	@echo "make bench-robust the image fit on generated shapes (thin rods, plates, knots, many parts, ...): the test half (<= 90 min)"
	@echo "make bench-hashgrid the optional hash-grid encoding against the default's dense grids, lego, first minute (~6 min)"
	@echo "make serve        results service on http://127.0.0.1:8000/ (PORT=..., RUNS=...)"
	@echo "make bench-service  results service: load test (500 runs, 2000 requests), then 1k/10k/100k records (~8 min)"
	@echo "make bench-disk   disk a completed lego run keeps, by artifact, per keep_checkpoint mode (~8 min)"
	@echo "make bench-sweep  the views sweep under +profile=ranking with 3 seeds, timed, verdicts read back (~30 min)"
	@echo "make bench-export task=export on finished runs: textured cow and lego against the volume renderer, floaters cleaned, 1024³ time and memory (~45 min)"
	@echo "make bench-supervised lego: the assignment's recipe with the default's mask term and hit rays against the default (~20 min; the plain recipe: make bench-volsdf)"
	@echo "make bench-photos dataset=photos: SfM poses of 60 rendered photos against the truth, 3 unrelated photos, fits on SfM vs true poses (~50 min)"
	@echo "make bench-peer   lego 128²: sdfrecon against nerfstudio (nerfacto, neus-facto) on the same CPU, in its own pinned venv and sdfrecon over seeds 0-2 (~90 min; the venv ~6 GB, once)"
	@echo "make bench-profile where one default lego step spends its time: phases, parts, matrix products against the sgemm peak (~2 min)"
	@echo "make sweep-views  20 views against all, VolSDF and NeuS, torus and lego, 3 seeds: the answer in ~30 min"

setup:
	@bash scripts/setup.sh

run: setup
	$(PY) -m sdfrecon +experiment=demo

render: setup
	$(PY) -m sdfrecon task=render scene=torus

test: setup
	$(PY) -m pytest -q -p no:cacheprovider -n auto --dist loadfile -m "not ray and not bench"

# the benchmark scripts end to end at tiny sizes (not in `make test`; .ci/run runs it): each
# `make bench-*` command's script, its JSON and its BENCHMARKS.md section (~3 min)
test-bench: setup
	$(PY) -m pytest -q -p no:cacheprovider -n auto --dist loadfile -m bench tests/benchmarks

# the Ray tests (not in `make test`; .ci/run runs both): a sweep on a local Ray instance, loopback
# clusters, a node killed mid-sweep, data and environment checked on each node (~3 min)
test-cluster: setup
	$(PY) -m pytest -q -p no:cacheprovider -m ray tests/launch/test_cluster.py tests/launch/test_sweep.py

# where the runs of a sweep (or of runs/) stand, from their records: make status DIR=runs/sweeps/<name>/<time>
status: setup
	$(PY) -m sdfrecon.records.status $(or $(DIR),runs)

stress: setup
	$(PY) benchmarks/stress.py --out benchmarks/results/stress.json

sweeps-quick: setup
	rc=0; for s in beta s views density; do $(PY) -m sdfrecon +sweep=$$s +profile=quick || rc=1; done; exit $$rc

bench: bench-trace bench-points bench-volsdf bench-geometry bench-layouts bench-robust bench-skips bench-service bench-threads bench-disk bench-sweep bench-export bench-photos bench-peer bench-profile
	$(PY) benchmarks/report.py

# every benchmark at a small size (about 3 minutes), into benchmarks/results/quick/
Q := benchmarks/results/quick
bench-quick: setup
	$(PY) benchmarks/bench_trace.py --sizes 256 --frames 1 --out $(Q)/trace.json
	$(PY) benchmarks/bench_points.py --datasets bunny --marks 10 --resolution 128 --out $(Q)/points.json
	$(PY) benchmarks/bench_volsdf.py --datasets torus --marks 15,30 --assignment-marks 30 --resolution 96 --out $(Q)/volsdf.json
	$(PY) benchmarks/bench_geometry.py --datasets hex_nut --marks 20 --resolution 128 --no-merge --out $(Q)/geometry.json
	$(PY) benchmarks/bench_skips.py --dataset torus --train-seconds 15 --views 2 --steps 5 --out $(Q)/skips.json
	$(PY) benchmarks/bench_service.py --runs 100 --requests 300 --scale 300 --out $(Q)/service.json
	$(PY) benchmarks/bench_profile.py --dataset synthetic --extra "scene=torus" --warmup 20 --steps 5 --out $(Q)/profile.json
	$(PY) benchmarks/report.py --results $(Q) --out $(Q)/BENCHMARKS.md

bench-trace: setup
	$(PY) benchmarks/bench_trace.py --out benchmarks/results/trace.json

bench-points: setup
	$(PY) benchmarks/bench_points.py --marks 10,30,60 --out benchmarks/results/points.json

bench-volsdf: setup
	$(PY) benchmarks/bench_volsdf.py --out benchmarks/results/volsdf.json

# surfaces against training time on VTK views of meshes (cow, hex nut, thin plane) and the torus;
# the default recipe at 60/120/300/600 s, the baseline and each switch off (nut, plane) at 60/120 s
bench-geometry: setup
	$(PY) benchmarks/bench_geometry.py --settings default,no_curvature --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets lego --settings default,no_curvature --marks 300,600 --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets hex_nut,plane --settings baseline,no_numerical,no_hit_rays,no_starve_guard --marks 60,120 --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets points:cow,points:hex_nut,points:plane,points:rods --points-settings default,raw --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets points:plane,points:rods --points-settings baseline --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets points:plane,points:rods --points-settings no_carve,raw_no_carve,raw_fixed_resolution --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets points:plane --points-settings no_normal_term,no_free_space,raw_no_free_space,raw_constant_eikonal,grid --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --datasets points:hex_nut --points-settings curvature --out benchmarks/results/geometry.json
	$(MAKE) bench-scans bench-scans-sweep

# issue 37: simulated depth scans of the same four meshes (6 sensors over the sphere or the upper hemisphere,
# noise 0.2% of the diagonal along the ray, sensor origins in the .ply) and without origins, then one ablation
# per use of the origins on the thin shapes seen from above; fits of 60 s, one at a time (~60 min)
bench-scans: setup
	$(PY) benchmarks/bench_geometry.py --marks 60 --datasets scan:plane,scan:rods,scan:cow,scan:hex_nut --scan-settings default,bare,hemisphere,hemisphere_bare --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --marks 60 --datasets scan:plane,scan:rods,scan:cow,scan:hex_nut --scan-settings hemisphere_all_normals --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --marks 60 --datasets scan:plane,scan:rods --scan-settings hemisphere_no_orient,hemisphere_no_rays,hemisphere_no_behind,hemisphere_no_carve_rays,hemisphere_origins_unused --out benchmarks/results/geometry.json

# the scans' views x noise sweep on the same meshes, and the 5 dev shapes the scan fit's defaults were tuned on
# (the robust benchmark's dev half, seen from above; the rods over the sphere too), each with every estimated
# normal used (~50 min)
bench-scans-sweep: setup
	$(PY) benchmarks/bench_geometry.py --marks 60 --datasets scan:plane,scan:rods,scan:cow,scan:hex_nut --scan-settings v6_n0.1,v6_n0.3,v12_n0.1,v12_n0.3 --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --marks 60 --datasets scan:thin_rods_10,scan:thin_rods_12,scan:thin_plates_20,scan:tubes_knots_30,scan:multi_part_40 --scan-settings hemisphere,hemisphere_all_normals --out benchmarks/results/geometry.json
	$(PY) benchmarks/bench_geometry.py --marks 60 --datasets scan:thin_rods_10,scan:thin_rods_12 --scan-settings default,all_normals --out benchmarks/results/geometry.json

# the cow's views in the Blender, DTU, nerfstudio and COLMAP layouts, each in its own world: the same surface?
bench-layouts: setup
	$(PY) benchmarks/bench_layouts.py --out benchmarks/results/layouts.json

# the image fit with the defaults on 16 shapes generated by code (issue 31; benchmarks/robust_shapes.py), the
# test half (odd seeds, 8 shapes, one fit at a time, <= 90 min); the dev half and more training seeds:
#   .venv/bin/python benchmarks/bench_robust.py --half dev --seeds 2
bench-robust: setup
	$(PY) benchmarks/bench_robust.py --half test --out benchmarks/results/robust.json --md benchmarks/BENCHMARKS.md

# two fits sharing the cores: step rates alone and side by side, OpenMP waiters spinning or sleeping
bench-threads: setup
	$(PY) benchmarks/bench_threads.py --steps 1500 --image-steps 700 --out benchmarks/results/threads.json

# the bytes a completed lego run keeps, by artifact, per task.train.keep_checkpoint mode
bench-disk: setup
	$(PY) benchmarks/bench_disk.py --out benchmarks/results/disk.json

bench-sweep: setup
	$(PY) benchmarks/bench_sweep.py --out benchmarks/results/sweep.json

# issue 33: three 600 s fits (cow, lego, torus_sky), each exported; the textured GLB rendered by VTK
# from the held-out cameras against the volume renderer, floaters cleaned, lego at 256/512/1024³
bench-export: setup
	$(PY) benchmarks/bench_export.py --out benchmarks/results/export.json --md benchmarks/BENCHMARKS.md

# issue 34: a rendered photo capture posed by pycolmap, scored against its true cameras; three unrelated
# photos; the default fit on the SfM poses against the same fit on the true ones (with and without masks)
bench-photos: setup
	$(PY) benchmarks/bench_photos.py --out benchmarks/results/photos.json --md benchmarks/BENCHMARKS.md

sweep-views: setup
	$(PY) -m sdfrecon +sweep=views +profile=ranking seeds=3

# issue 32: the assignment's recipe with the default's supervision (mask term, hit rays) against the default
# (bench-volsdf runs it beside the plain recipe too)
# sdfrecon against a third-party system on the same CPU (issue 32): nerfstudio in .peer-venv, made from
# benchmarks/peer/requirements.txt by the script (not a project dependency)
bench-peer: setup
	$(PY) benchmarks/bench_peer.py --seeds 0,1,2 --out benchmarks/results/peer.json --md benchmarks/BENCHMARKS.md

bench-profile: setup
	$(PY) benchmarks/bench_profile.py --out benchmarks/results/profile.json --md benchmarks/BENCHMARKS.md

bench-supervised: setup
	$(PY) benchmarks/bench_volsdf.py --datasets lego --settings assignment_supervised,default --marks 15,20,30,45,60,120 --assignment-marks 600 --out benchmarks/results/supervised.json

# not in `make bench`: the hash grid is optional and loses on this CPU (BENCHMARKS.md keeps its section)
bench-hashgrid: setup
	$(PY) benchmarks/bench_volsdf.py --datasets lego --settings default,hashgrid --marks 15,20,30,45,60 --out benchmarks/results/hashgrid.json

RUNS ?= runs
PORT ?= 8000
serve: setup
	$(PY) -m service --runs $(RUNS) --host 127.0.0.1 --port $(PORT)

bench-skips: setup
	$(PY) benchmarks/bench_skips.py --out benchmarks/results/skips.json

bench-service: setup
	$(PY) benchmarks/bench_service.py --scale 1000,10000,100000 --out benchmarks/results/service.json

clean:
	rm -rf runs/render runs/fit_points runs/fit_images runs/sweeps runs/failed .pytest_cache
