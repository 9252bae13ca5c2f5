#!/usr/bin/env bash
# Builds and tests the language bindings against the freshly built libstdgen.so, as scripts/test does:
#   python  a fresh venv under target/bindings/, `pip install bindings/python pytest` (cffi and numpy come
#           as the package's dependencies, from PyPI), then the pytest suite (bindings/python/tests)
#   csharp  mcs compiles bindings/csharp/Stdgen.cs and tests/Test.cs, gcc builds tests/layout.c (the C
#           struct layouts), and mono runs the console test (layouts, a polled job, copy-out, errors, GLB,
#           a generation from a picture)
#   Both picture tests convert the tiny golden pipelines with the stdgen CLI beside libstdgen.so.
#   unity   the Unity package's copy of Stdgen.cs is the same as bindings/csharp's, its .meta files pass
#           tools/check-unity-meta.py, broken copies of the package are refused (self-test), and the
#           sample type-checks with mcs against a stand-in for the UnityEngine members it uses
# Usage: bindings/run.sh [python|csharp|unity|all]   (default all; after `cargo build --release`)
# Needs what scripts/setup installs (python3-venv, mono-mcs, mono-runtime, gcc).
set -euo pipefail
cd "$(dirname "$0")/.."
repo="$PWD"
what="${1:-all}"
case "$what" in python | csharp | unity | all) ;; *)
    echo "bindings/run.sh: unknown binding '$what' (python, csharp, unity or all)" >&2
    exit 2
    ;;
esac
target_dir="${CARGO_TARGET_DIR:-target}"
[[ "$target_dir" = /* ]] || target_dir="$repo/$target_dir"
lib="$target_dir/release/libstdgen.so"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
export STDGEN_VALIDATION="${STDGEN_VALIDATION:-1}"
out="$target_dir/bindings"
mkdir -p "$out"

step_started=0
step() {
    step_started=$EPOCHREALTIME
    echo "== bindings: $1"
}
step_done() { awk -v a="$step_started" -v b="$EPOCHREALTIME" -v s="$1" 'BEGIN { printf "== bindings: %s took %.1f s\n", s, b - a }'; }

need_lib() {
    [[ -f "$lib" ]] || { echo "bindings/run.sh: $lib is missing: cargo build --release" >&2; exit 1; }
}

check_python() {
    need_lib
    step "python: fresh venv + pip install"
    rm -rf "$out/venv"
    python3 -m venv "$out/venv"
    "$out/venv/bin/pip" install --quiet --disable-pip-version-check "$repo/bindings/python" "pytest>=7"
    step_done "python: venv + install"
    step "python: pytest"
    # From outside the source folder, so the installed package (not bindings/python/src) is what runs.
    (cd "$out" && STDGEN_LIBRARY="$lib" "$out/venv/bin/python" -m pytest -q -p no:cacheprovider \
        "$repo/bindings/python/tests")
    step_done "python: pytest"
}

check_csharp() {
    need_lib
    local cs="$out/csharp"
    rm -rf "$cs"
    mkdir -p "$cs"
    step "csharp: mcs + gcc"
    mcs -nologo -warnaserror -target:library -out:"$cs/Stdgen.dll" bindings/csharp/Stdgen.cs
    mcs -nologo -warnaserror -r:"$cs/Stdgen.dll" -out:"$cs/Test.exe" bindings/csharp/tests/Test.cs
    gcc -std=c99 -Wall -Wextra -Werror -Iinclude bindings/csharp/tests/layout.c -o "$cs/layout"
    "$cs/layout" >"$cs/layout.txt"
    step_done "csharp: build"
    step "csharp: mono tests/Test.exe"
    (cd "$cs" && LD_LIBRARY_PATH="$(dirname "$lib")${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" \
        mono Test.exe layout.txt "$cs" "$(dirname "$lib")" "$repo")
    step_done "csharp: test"
}

check_unity() {
    step "unity: package copy and .meta files"
    bindings/sync-unity.sh --check
    local pkg=bindings/unity/com.stdgen.sdk placeholder=Runtime/Plugins/x86_64/libstdgen.so
    python3 tools/check-unity-meta.py --ignore "$placeholder" "$pkg"
    # Self-test: each broken copy must be refused, or the check checks nothing.
    local t="$out/unity-selftest"
    local breakage
    for breakage in "rm Runtime/Stdgen.cs.meta" "touch Runtime/orphan.cs.meta" \
        "cp README.md.meta Runtime/Stdgen.cs.meta" "sed -i 's/^guid:.*/guid: 1234/' package.json.meta" \
        "cp README.md.meta Runtime.meta"; do
        rm -rf "$t"
        cp -r "$pkg" "$t"
        (cd "$t" && eval "$breakage")
        if python3 tools/check-unity-meta.py --ignore "$placeholder" "$t" 2>/dev/null; then
            echo "bindings/run.sh: check-unity-meta.py accepted a package after '$breakage'" >&2
            exit 1
        fi
    done
    rm -rf "$t"
    echo "== bindings: unity: 5 broken copies refused"
    # The sample, type-checked against the package's bindings and a stand-in for the UnityEngine members it
    # uses (bindings/unity/tests/UnityEngineStub.cs): Unity itself does not run here.
    mkdir -p "$out/unity"
    mcs -nologo -warnaserror -target:library -out:"$out/unity/StdgenSample.dll" "$pkg/Runtime/Stdgen.cs" \
        bindings/unity/tests/UnityEngineStub.cs "$pkg/Samples~/CharacterDemo/StdgenCharacter.cs"
    echo "== bindings: unity: the sample type-checks (mcs, against a UnityEngine stand-in)"
    step_done "unity"
}

case "$what" in
python) check_python ;;
csharp) check_csharp ;;
unity) check_unity ;;
all)
    check_python
    check_csharp
    check_unity
    ;;
esac
echo "== bindings: $what passed"
