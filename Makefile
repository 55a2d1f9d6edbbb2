# The two commands of the README: `make demo` and `make test` (both set up .venv first).
.PHONY: demo test setup setup-test setup-web serve load-web benchmark benchmark-accuracy benchmark-occlusion benchmark-groups benchmark-crops benchmark-face-size benchmark-no-face benchmark-way-up benchmark-startup benchmark-large benchmark-confidence benchmark-batch experiment models clean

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

# Every emotion stage, 10 person-independent splits, leave-one-person-out, frl_london (about 25 minutes).
benchmark-accuracy: setup
	.venv/bin/python benchmarks/bench_accuracy.py --seeds 10 --lopo

# Glasses, sunglasses and a mask drawn on the faces, 3 person-independent splits, frl_london (about 12 minutes).
benchmark-occlusion: setup
	.venv/bin/python benchmarks/bench_occlusion.py --seeds 3 --figure docs/occlusions.jpg

# Three frl_london faces an image, the middle one masked: which detector finds which (about 2 minutes).
benchmark-groups: setup
	.venv/bin/python benchmarks/bench_groups.py

# frl_london's faces cut to tight crops, with and without the bordered search (about 5 minutes).
benchmark-crops: setup
	.venv/bin/python benchmarks/bench_crops.py

# frl_london's faces at 32-128 px in a 640x480 frame: how small a face is still read (about 4 minutes).
benchmark-face-size: setup
	.venv/bin/python benchmarks/bench_face_size.py

# Images without a face, the screen off and on; --check: every taiwanese / frl_london result the same (about 25 minutes).
benchmark-no-face: setup
	.venv/bin/python benchmarks/bench_no_face.py --check

# Which way up the fallback's turned faces are read, BlazeFace alone and with the cascade's opinion (docs/bench_way_up.txt, about 6 minutes).
benchmark-way-up: setup
	.venv/bin/python benchmarks/bench_way_up.py --angles 0,15,25,45,90,135,180

# How long the command takes to start (docs/bench_startup.txt).
benchmark-startup: setup
	.venv/bin/python benchmarks/bench_startup.py

# Phone-sized photos: their shrinks in one step and halved first (docs/bench_large.txt).
benchmark-large: setup
	.venv/bin/python benchmarks/bench_large.py

# Whether the emotion stages' probabilities mean what they say: taiwanese by person, frl_london (about 6 minutes).
benchmark-confidence: setup
	.venv/bin/python benchmarks/bench_confidence.py --seeds 5 --figure docs/confidence.png

# The shipped models, trained on all of the taiwanese set (research use only; see README).
TAIWANESE ?= ../shared/datasets/taiwanese
models: setup
	.venv/bin/emrec train $(TAIWANESE) --grouped --stage single --out emrec/data/model_contour.json
	.venv/bin/emrec train $(TAIWANESE) --grouped --stage single --points landmarks --align --out emrec/data/model_landmarks.json

# Chapter 6 of the thesis on the taiwanese set, written to docs/results/ (about 5 minutes).
experiment: setup
	.venv/bin/emrec experiment ../shared/datasets/taiwanese --out docs/results

setup-web:
	tools/setup.sh web

# The web GUI of section 5.3 on http://127.0.0.1:8000/ (DATA="dir ..." adds data roots).
serve: setup-web
	.venv/bin/emrec serve $(if $(DATA),--data-root $(DATA))

load-web: setup-test
	.venv/bin/python benchmarks/load_web.py

benchmark-batch: setup-test
	.venv/bin/python benchmarks/bench_batch.py

clean:
	rm -rf out .pytest_cache
