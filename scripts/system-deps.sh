#!/usr/bin/env bash
# System libraries pickpoint needs beyond Python packages, installed with apt when missing:
# - EGL with Mesa's software rasteriser (llvmpipe): MuJoCo renders the simulated cameras
#   offscreen on the CPU (MUJOCO_GL=egl).
# - Chromium and its WebDriver, headless: the dashboard's browser test
#   (tests/app/test_dashboard_live.py) drives the real page with selenium.
set -euo pipefail

missing=()
ldconfig -p | grep -q 'libEGL.so.1' || missing+=(libegl1)
ldconfig -p | grep -q 'libEGL_mesa.so.0' || missing+=(libegl-mesa0)
compgen -G '/usr/lib/*/dri/swrast_dri.so' >/dev/null || missing+=(libgl1-mesa-dri)
ldconfig -p | grep -q 'libOpenGL.so.0' || missing+=(libopengl0)
command -v chromium >/dev/null || missing+=(chromium)
command -v chromedriver >/dev/null || missing+=(chromium-driver)

if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi
echo "pickpoint: installing system packages: ${missing[*]}"
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
    echo "pickpoint: please install ${missing[*]} (needs root and apt-get)" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
