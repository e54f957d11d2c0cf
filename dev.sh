#!/usr/bin/env bash
# Sets up everything the project needs on a fresh Debian/Ubuntu machine, then runs one job.
#
#   ./dev.sh run  [p3p run options]   render, detect, track and evaluate the built-in default
#   ./dev.sh test [pytest options]    the default test suite (slow suites: ./dev.sh test -m slow)
#   ./dev.sh mutate [MODULE ...]      mutation testing of the core modules (minutes per module)
#   ./dev.sh setup                    only set up
#
# Set-up is idempotent and quick when nothing changed: it installs Debian's libllvm19 (Mitsuba's
# LLVM backend needs LLVM >= 19) and mesa-vulkan-drivers (a software Vulkan driver, so the rerun
# viewer runs headless without a GPU: p3p view --screenshot, the report's viewer pictures and
# their tests) when they are missing and we are root, creates .venv and installs the project with
# its dev extras there, and reinstalls only when pyproject.toml changes.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"

VENV="${P3P_VENV:-.venv}"
PYTHON="${PYTHON:-python3}"

say() { printf 'dev.sh: %s\n' "$*" >&2; }

have_llvm19() {
    # Dr.Jit loads the newest libLLVM it finds in the system library folders (or DRJIT_LIBLLVM_PATH).
    # grep reads its whole input (no -q): under pipefail, a grep -q that stops at the first match
    # can kill the writer with SIGPIPE and make the pipeline fail although the library is there.
    [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -e "${DRJIT_LIBLLVM_PATH}" ] && return 0
    ldconfig -p 2>/dev/null | grep -E 'libLLVM(-|\.so\.)(19|[2-9][0-9])' >/dev/null && return 0
    ls /usr/lib/*/libLLVM*.so.* /usr/lib/libLLVM*.so.* 2>/dev/null |
        grep -E 'libLLVM(-|\.so\.)(19|[2-9][0-9])' >/dev/null
}

have_vulkan_driver() {
    # The Vulkan loader finds drivers through their manifests (or VK_ICD_FILENAMES).
    [ -n "${VK_ICD_FILENAMES:-}" ] && return 0
    local f
    for f in /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json /usr/local/share/vulkan/icd.d/*.json; do
        [ -e "$f" ] && return 0
    done
    return 1
}

can_apt_install() { [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; }

apt_install() {  # apt_install PACKAGE: quietly, updating the lists once if the first try fails
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "$1" >/dev/null 2>&1 || {
        apt-get update -q >/dev/null 2>&1 || true
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q "$1" >/dev/null 2>&1
    }
}

ensure_system_packages() {
    if ! have_llvm19; then
        if can_apt_install; then
            say "installing libllvm19 (Mitsuba's llvm_ad_rgb variant needs LLVM >= 19)"
            apt_install libllvm19 ||
                say "could not install libllvm19; rendering falls back to the slow scalar_rgb variant"
        else
            say "libLLVM >= 19 not found and not root: rendering will fall back to the slow scalar_rgb variant."
            say "  fix: sudo apt-get install libllvm19   (or set DRJIT_LIBLLVM_PATH to a libLLVM.so >= 19)"
        fi
    fi
    if ! have_vulkan_driver; then
        if can_apt_install; then
            say "installing mesa-vulkan-drivers (the rerun viewer's headless pictures need a Vulkan driver)"
            apt_install mesa-vulkan-drivers ||
                say "could not install mesa-vulkan-drivers; the report will say why it has no viewer pictures"
        else
            say "no Vulkan driver found and not root: no headless viewer pictures (p3p view --screenshot, the report's)."
            say "  fix: sudo apt-get install mesa-vulkan-drivers"
        fi
    fi
}

ensure_venv() {
    local stamp="$VENV/.p3p-installed"
    local want
    want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
    if [ -x "$VENV/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
        return 0
    fi
    if [ ! -x "$VENV/bin/python" ]; then
        say "creating $VENV"
        "$PYTHON" -m venv "$VENV"
    fi
    say "installing the project and its dependencies into $VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
    "$VENV/bin/python" -m pip install -q -e '.[dev]'
    say "compiling the Gao & Chen, Grunert and filter kernels (numba caches them in track/*/__pycache__)"
    "$VENV/bin/python" -c 'from track.solvers.front import warm_up; warm_up()'
    "$VENV/bin/python" -c 'from track.tracker.filter import warm_up; warm_up()'
    echo "$want" >"$stamp"
}

job="${1:-run}"
[ $# -gt 0 ] && shift
ensure_system_packages
ensure_venv
case "$job" in
    setup) say "set-up complete" ;;
    run) exec "$VENV/bin/p3p" run "$@" ;;
    test) exec "$VENV/bin/python" -m pytest -q "$@" ;;
    mutate) exec "$VENV/bin/python" -m tests.mutation "$@" ;;
    *) say "unknown job '$job': use run, test, mutate or setup"; exit 2 ;;
esac
