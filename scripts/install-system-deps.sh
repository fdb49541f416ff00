#!/usr/bin/env bash
# Install the system (Debian) packages the project needs, in two sets:
#   main  (`make reproduce`): the C++ tool-chain for the compiled core (g++, cmake; GNU time
#         to report the build's time and memory). Nothing else: the reproduction renders no
#         browser page and no offscreen OpenGL.
#   test  (`make test`): main, plus headless Chromium for the report and 3-D view tests, a
#         font for it, and Mesa's EGL with its software rasterizer for MuJoCo's offscreen
#         rendering tests (`coopmanip animate`, MUJOCO_GL=egl: no GPU or display needed).
# Usage: install-system-deps.sh [main|test]   (default: test, everything)
# Idempotent: installs nothing when everything is already there. Needs root (or
# password-less sudo) and Debian's apt for what is missing.
set -euo pipefail

say() { echo "install-system-deps: $*"; }
die() { echo "install-system-deps: ERROR: $*" >&2; exit 1; }

mode=${1:-test}
case "$mode" in
    main | test) ;;
    *) die "unknown set '$mode'; give main or test" ;;
esac

need=()
for tool in g++:g++ cmake:cmake /usr/bin/time:time; do
    cmd=${tool%%:*}; pkg=${tool##*:}
    if command -v "$cmd" >/dev/null 2>&1; then
        say "$cmd found"
    else
        need+=("$pkg")
    fi
done

if [ "$mode" = test ]; then
    if command -v chromium >/dev/null 2>&1; then
        say "chromium found at $(command -v chromium)"
    else
        need+=(chromium)
    fi
    # A font for text rendering (Chromium draws nothing legible without one).
    if command -v fc-list >/dev/null 2>&1 && [ -n "$(fc-list 2>/dev/null | head -n 1)" ]; then
        say "fonts found"
    elif [ -e /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ]; then
        say "fonts found (DejaVu)"
    else
        need+=(fonts-dejavu-core)
    fi

    # Offscreen OpenGL for MuJoCo (MUJOCO_GL=egl): the EGL loader, Mesa's EGL vendor library
    # and the DRI drivers (llvmpipe, the CPU rasterizer, is in swrast_dri.so).
    has_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
    for lib in libEGL.so.1:libegl1 libEGL_mesa.so.0:libegl-mesa0; do
        name=${lib%%:*}; pkg=${lib##*:}
        if has_lib "$name"; then
            say "$name found"
        else
            need+=("$pkg")
        fi
    done
    if compgen -G "/usr/lib/*/dri/swrast_dri.so" >/dev/null || compgen -G "/usr/lib/dri/swrast_dri.so" >/dev/null; then
        say "Mesa software rasterizer (swrast_dri.so) found"
    else
        need+=(libgl1-mesa-dri)
    fi
fi

if [ ${#need[@]} -eq 0 ]; then
    say "nothing to install ($mode set)"
    exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
    SUDO=()
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    SUDO=(sudo -n)
else
    die "missing ${need[*]}; run this script as root (or with password-less sudo), or install them yourself: apt-get install ${need[*]}"
fi
command -v apt-get >/dev/null 2>&1 || die "missing ${need[*]} and apt-get is not available (not Debian/Ubuntu); install them with your package manager"

export DEBIAN_FRONTEND=noninteractive
say "running: apt-get update"
"${SUDO[@]}" apt-get update -q || die "apt-get update failed"
say "running: apt-get install -y --no-install-recommends ${need[*]}"
"${SUDO[@]}" apt-get install -y -q --no-install-recommends "${need[@]}" || die "apt-get install ${need[*]} failed"

if [[ " ${need[*]} " == *" chromium "* ]]; then
    command -v chromium >/dev/null 2>&1 || die "chromium was installed but is not on PATH"
    say "installed $(chromium --version 2>/dev/null || echo chromium)"
fi
say "done"
