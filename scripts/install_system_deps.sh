#!/usr/bin/env bash
# System packages the Python stack cannot bring itself: headless OpenGL for MuJoCo
# rendering (EGL, with OSMesa as the fallback), and Chromium, the browser that
# tests/test_browser.py and scripts/screenshot_notebook.py drive (playwright, with no
# browser download of its own). Idempotent; installs with apt-get only when something is
# missing and we are root, and never fails the set-up: what it cannot install is a warning.
set -euo pipefail
missing=()
ldconfig -p | grep -q 'libEGL.so.1' || missing+=(libegl1)
ldconfig -p | grep -q 'libOSMesa.so' || missing+=(libosmesa6)
ldconfig -p | grep -q 'libGL.so.1' || missing+=(libgl1)
[ -x /usr/bin/chromium ] || missing+=(chromium)
if [ ${#missing[@]} -eq 0 ]; then exit 0; fi
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "installing system packages: ${missing[*]}"
    # best effort: without apt's servers (offline, a proxy) the set-up goes on, with a warning
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null; }; then
        echo "warning: apt-get could not install ${missing[*]}; without the GL libraries everything" >&2
        echo "         but rendering works, without chromium the browser test skips" >&2
    fi
else
    echo "warning: missing system packages: ${missing[*]}" >&2
    echo "         install them (e.g. sudo apt-get install ${missing[*]}); without the GL libraries" >&2
    echo "         everything but rendering works, without chromium the browser test skips" >&2
fi
