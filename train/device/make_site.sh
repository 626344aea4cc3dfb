#!/usr/bin/env bash
# Build .gpu/site.tar.xz: the Python packages the device machine lacks (cp312 wheels, unpacked and
# trimmed to ~7 MB), to carry with `run(..., carry=[".gpu"])`. Run here, in the repository root.
# The device image already has jax (CUDA), flax, optax, orbax, numpy, matplotlib, pyyaml, tqdm.
set -euo pipefail
cd "$(dirname "$0")/../.."
grep -qx "/.gpu/" .git/info/exclude 2>/dev/null || echo "/.gpu/" >> .git/info/exclude
mkdir -p .gpu/wheels
for p in mujoco==3.17.0 mujoco-mjx==3.17.0 brax==0.14.2 ml-collections==1.1.0 tensorboardx==2.6.5 \
         trimesh==5.2.4 mediapy==1.2.7 glfw==2.11.1 pyopengl==3.1.10 jaxopt==0.8.5; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 -d .gpu/wheels "$p"
done
rm -rf /tmp/mjnav-site && mkdir -p /tmp/mjnav-site/site
for w in .gpu/wheels/*.whl; do (cd /tmp/mjnav-site/site && unzip -q -o "$OLDPWD/$w"); done
# Not needed to train or benchmark: MuJoCo's experimental modules, MJX's test data, Filament rendering.
rm -rf /tmp/mjnav-site/site/mujoco/experimental /tmp/mjnav-site/site/mujoco/mjx/test_data \
       /tmp/mjnav-site/site/mujoco/_render_filament*
tar cJf .gpu/site.tar.xz -C /tmp/mjnav-site site
ls -la .gpu/site.tar.xz
