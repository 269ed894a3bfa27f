#!/usr/bin/env bash
# System libraries pickpoint needs beyond Python packages, installed with apt when missing.
#   scripts/system-deps.sh [dev]   what `make install` runs: a developer's machine, the simulated cell
#   scripts/system-deps.sh real    a real cell's (README, "Real cell")
# dev:
# - EGL with Mesa's software rasteriser (llvmpipe): MuJoCo renders the simulated cameras
#   offscreen on the CPU (MUJOCO_GL=egl).
# - Chromium and its WebDriver, headless: the dashboard's browser test
#   (tests/app/service/test_dashboard_live.py) drives the real page with selenium.
# - Mosquitto: the MQTT tests (tests/app/service/test_mqtt*.py) run a real broker.
# - PostgreSQL's server: the store tests run on a real one too, started by a fixture in a
#   temporary folder (tests/fixtures/postgres.py); in CI they fail, never skip, without it.
# real:
# - libusb-1.0: pyrealsense2 (the realsense extra) loads it to reach the cameras.
set -euo pipefail

mode=${1:-dev}
missing=()
case "$mode" in
dev)
    ldconfig -p | grep -q 'libEGL.so.1' || missing+=(libegl1)
    ldconfig -p | grep -q 'libEGL_mesa.so.0' || missing+=(libegl-mesa0)
    compgen -G '/usr/lib/*/dri/swrast_dri.so' >/dev/null || missing+=(libgl1-mesa-dri)
    ldconfig -p | grep -q 'libOpenGL.so.0' || missing+=(libopengl0)
    command -v chromium >/dev/null || missing+=(chromium)
    command -v chromedriver >/dev/null || missing+=(chromium-driver)
    [ -x /usr/sbin/mosquitto ] || missing+=(mosquitto)
    compgen -G '/usr/lib/postgresql/*/bin/initdb' >/dev/null || missing+=(postgresql)
    ;;
real)
    ldconfig -p | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
    ;;
*)
    echo "usage: $0 [dev|real]" >&2
    exit 2
    ;;
esac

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
