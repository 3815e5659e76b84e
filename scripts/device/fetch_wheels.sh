#!/usr/bin/env bash
# Fetch the wheels the device machine lacks (mujoco and mujoco-mjx with what they need, for Python 3.12 there)
# into .whl/ (ignored through .git/info/exclude), then drop what nothing here imports: mujoco-mjx's test_data
# (6.5 MB of test models) and mujoco's experimental/ (15.8 MB: the Studio viewer, Dear ImGui, ImPlot), so that
# the wheels (37 MB -> 16 MB) leave room in a call's 64 MiB for a resumable run's pieces in .carry/.
# Run from the repository root, on this machine (the device has no network):
#   bash scripts/device/fetch_wheels.sh          (SLIM=0: keep the wheels whole; delete .whl/ first to refetch)
set -eu -o pipefail
mkdir -p .git/info
grep -qx '.whl/' .git/info/exclude 2>/dev/null || echo ".whl/" >> .git/info/exclude
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl \
  mujoco==3.17.0 mujoco-mjx==3.17.0 absl-py etils glfw pyopengl websockets trimesh
[ "${SLIM:-1}" = 0 ] || python3 - <<'PY'
import glob
import os
import zipfile

DROP = {"mujoco_mjx-*.whl": "mujoco/mjx/test_data/", "mujoco-*.whl": "mujoco/experimental/"}
for pattern, prefix in DROP.items():
    for wheel in glob.glob(f".whl/{pattern}"):
        slim = wheel + ".slim"
        with zipfile.ZipFile(wheel) as zin, zipfile.ZipFile(slim, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                if item.filename.startswith(prefix):
                    continue
                data = zin.read(item.filename)
                if item.filename.endswith(".dist-info/RECORD"):  # pip installs what RECORD lists
                    data = b"\n".join(line for line in data.split(b"\n") if not line.startswith(prefix.encode()))
                zout.writestr(item, data)
        os.replace(slim, wheel)
PY
du -sh .whl
