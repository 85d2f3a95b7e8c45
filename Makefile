# The two newcomer commands: `make demo` and `make test`. Both create .venv on first use.
PY := .venv/bin/python
DEMO := build/demo_take

.PHONY: demo test test-fast lint bench venv clean extension

venv: .venv/.installed

.venv/.installed: requirements.txt Makefile
	python3 -m venv .venv
	.venv/bin/pip install -q --disable-pip-version-check -r requirements.txt
	# `python -m smd_handcap` from any folder: the checkout on the venv's path
	.venv/bin/python -c "import site, pathlib; pathlib.Path(site.getsitepackages()[0], 'smd_handcap_checkout.pth').write_text('$(CURDIR)\n')"
	touch $@

# synthesise a take of the built-in hand, track it, score it, bake the result (no second
# solve) onto the built-in rig in Blender (bpy wheel) and export FBX
demo: venv
	$(PY) -m smd_handcap synth $(DEMO) --motion grasp --frames 90 --width 320 --height 240
	$(PY) -m smd_handcap track $(DEMO) --out build/demo_result.npz
	$(PY) -m smd_handcap score $(DEMO) build/demo_result.npz
	$(PY) -m smd_handcap bake $(DEMO) --result build/demo_result.npz --save build/demo.blend --export build/demo.fbx --force

# one BLAS thread, as `python -m smd_handcap` runs: the golden results are compared to the bit,
# and another thread count rounds differently (set here: NumPy is loaded before any conftest runs)
BLAS1 := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

test: venv
	$(BLAS1) $(PY) -m pytest -q tests

# the core's unit tests, no bpy and no whole-take tracking (under a minute)
test-fast: venv
	$(BLAS1) $(PY) -m pytest -q tests -m "not slow and not blender"

lint: venv
	.venv/bin/ruff check .

bench: venv
	$(PY) -m bench

extension: venv
	$(PY) tools/build_extension.py

clean:
	rm -rf build
