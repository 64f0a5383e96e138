#!/usr/bin/env bash
# Install gaitforge's build of pybullet into the environment of a Python interpreter.
#
#   scripts/install_pybullet.sh [PYTHON]        (default: .venv/bin/python)
#
# It is pybullet 3.2.7 from its PyPI source release with one patch, third_party/pybullet-3.2.7-gaitforge.patch,
# which makes two of Bullet's contact rules ODE's (SimSpark's engine) when asked (docs/physics.md, the
# `simspark` preset):
#   * friction: Bullet caps the combined friction coefficient of two bodies at 10, while ODE lets it
#     be infinite, and FC Portugal's get-up needs more than 10. The build caps it at 1e4 and says so
#     as pybullet.GAITFORGE_FRICTION_CAP;
#   * the surface layer: pybullet.gaitforgeSetOdeSurfaceLayer(1) makes a multibody contact shallower
#     than the contact slop hold its depth, as in ODE, instead of sinking to the slop (off by default).
# It is stock Bullet in every other respect, so coefficients of 10 or less with the switch off (the
# default `gaitforge` preset) behave bit for bit.
#
# The wheel is built once (about 10 min on 2 cores) and kept in $GAITFORGE_WHEEL_CACHE (default
# ~/.cache/gaitforge/wheels, shared by every clone), in a folder named by the patch's checksum so
# that a changed patch is built anew. The build needs a C++ compiler and `patch`. An interpreter
# that already has this build is left alone.
set -euo pipefail
cd "$(dirname "$0")/.."

PY="${1:-.venv/bin/python}"
VERSION=3.2.7
LOCAL=gaitforge.2
PATCH="third_party/pybullet-$VERSION-gaitforge.patch"
CACHE="${GAITFORGE_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/gaitforge/wheels}/$(sha256sum "$PATCH" | cut -c1-12)"

has_build() {
    "$PY" - <<'EOF' >/dev/null 2>&1
import contextlib, io, sys
with contextlib.redirect_stdout(io.StringIO()):
    import pybullet
sys.exit(0 if getattr(pybullet, "GAITFORGE_FRICTION_CAP", 0) and hasattr(pybullet, "gaitforgeSetOdeSurfaceLayer") else 1)
EOF
}

if has_build; then
    exit 0
fi

mkdir -p "$CACHE"
wheel=$(ls "$CACHE"/pybullet-"$VERSION+$LOCAL"-*.whl 2>/dev/null | head -n 1 || true)
if [ -z "$wheel" ]; then
    work=$(mktemp -d)
    trap 'rm -rf "$work"' EXIT
    echo "building pybullet $VERSION+$LOCAL (once; about 10 min on 2 cores)"
    "$PY" -m pip install --quiet setuptools wheel
    "$PY" -m pip download --quiet --no-binary :all: --no-deps "pybullet==$VERSION" -d "$work"
    tar xzf "$work/pybullet-$VERSION.tar.gz" -C "$work"
    patch --quiet -d "$work/pybullet-$VERSION" -p1 < "$PATCH"
    "$PY" -m pip wheel --quiet --no-deps --no-build-isolation -w "$work/dist" "$work/pybullet-$VERSION" >/dev/null
    cp "$work"/dist/pybullet-"$VERSION+$LOCAL"-*.whl "$CACHE"/
    wheel=$(ls "$CACHE"/pybullet-"$VERSION+$LOCAL"-*.whl | head -n 1)
fi
"$PY" -m pip install --quiet --no-deps --force-reinstall "$wheel"
has_build || { echo "install_pybullet.sh: $wheel installed, but pybullet lacks GAITFORGE_FRICTION_CAP or gaitforgeSetOdeSurfaceLayer" >&2; exit 1; }
