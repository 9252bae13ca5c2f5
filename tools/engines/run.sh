#!/usr/bin/env bash
# Builds and tests what of the engine samples can be built and tested without the engines, against the
# freshly built library (as scripts/test does, after `cargo build --release`):
#   unreal   unreal_sample/Source/StdgenRuntime/Public/StdgenMeshBuilder.h, the plugin's engine-independent part
#            (also used by the Godot 4 extension), compiled into tools/engines/mesh_builder_test.cpp with
#            g++ -std=c++17 -Wall -Wextra -Werror -pedantic and Address/UndefinedBehaviorSanitizer (LeakSanitizer
#            on, lavapipe's own leaks suppressed by tests/c/lsan.supp) and run: a reference-character job polled
#            as a game loop would, every layer copied for Unreal and for Godot, counts, the exact frame mapping,
#            up / height / facing, winding under each engine's rule (and the unconverted winding failing it),
#            refused bad input. The Unreal plugin's own .h/.cpp/.Build.cs are NOT compiled: no Unreal Engine here.
#   godot4   builds the GDExtension (godot_sample/godot4/build.sh: g++ -Werror against Godot 4.3's
#            gdextension_interface.h from the gdextension-api crate) and loads it without Godot
#            (tools/engines/godot4_load_test.cpp: entry symbol, dependencies, every interface function it
#            asks for documented in the header, refusal when one is missing). Godot 4 itself is NOT run.
# Usage: tools/engines/run.sh [unreal|godot4|all]   (default all)
set -euo pipefail
cd "$(dirname "$0")/../.."
repo="$PWD"
what="${1:-all}"
case "$what" in unreal | godot4 | all) ;; *)
    echo "tools/engines/run.sh: unknown part '$what' (unreal, godot4 or all)" >&2
    exit 2
    ;;
esac
target_dir="${CARGO_TARGET_DIR:-target}"
[[ "$target_dir" = /* ]] || target_dir="$repo/$target_dir"
lib_dir="$target_dir/release"
[[ -f "$lib_dir/libstdgen.so" ]] || { echo "tools/engines/run.sh: $lib_dir/libstdgen.so is missing: cargo build --release" >&2; exit 1; }
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
export STDGEN_VALIDATION="${STDGEN_VALIDATION:-1}"
out="$target_dir/engines"
mkdir -p "$out"

step_started=0
step() {
    step_started=$EPOCHREALTIME
    echo "== engines: $1"
}
step_done() { awk -v a="$step_started" -v b="$EPOCHREALTIME" -v s="$1" 'BEGIN { printf "== engines: %s took %.1f s\n", s, b - a }'; }

check_unreal() {
    step "StdgenMeshBuilder.h alone under stricter warnings (-Wshadow -Wconversion -Wsign-conversion -Wold-style-cast)"
    # Unreal builds plugins with shadowing as an error; keep the shared header clean of that and more.
    printf '#include "StdgenMeshBuilder.h"\n' >"$out/header_only.cpp"
    g++ -std=c++17 -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -Wsign-conversion -Wold-style-cast \
        -fsyntax-only -I include -I unreal_sample/Source/StdgenRuntime/Public "$out/header_only.cpp"
    step_done "StdgenMeshBuilder.h alone"

    step "StdgenMeshBuilder.h test build (g++ -std=c++17 -Wall -Wextra -Werror -pedantic, ASan + UBSan)"
    g++ -std=c++17 -Wall -Wextra -Werror -pedantic -g -O1 -fsanitize=address,undefined -fno-omit-frame-pointer \
        -I include -I unreal_sample/Source/StdgenRuntime/Public tools/engines/mesh_builder_test.cpp \
        -L "$lib_dir" -lstdgen -Wl,-rpath,"$lib_dir" -o "$out/mesh_builder_test"
    step_done "StdgenMeshBuilder.h test build"

    step "StdgenMeshBuilder.h test run (reference character 64x64x96 on a polled job, lavapipe, validation on)"
    local preload asan lvp=""
    asan="$(gcc -print-file-name=libasan.so)"
    for f in /usr/lib/x86_64-linux-gnu/libvulkan_lvp.so /usr/lib64/libvulkan_lvp.so; do [[ -f "$f" ]] && { lvp="$f"; break; }; done
    # The sanitizer runtime first; lavapipe kept loaded to the end so the suppression can name its module.
    preload="$asan${lvp:+ $lvp}"
    local log="$out/mesh_builder_test.log" rc=0
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 \
        LSAN_OPTIONS="suppressions=$repo/tests/c/lsan.supp:print_suppressions=0" \
        UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 LD_PRELOAD="$preload" \
        "$out/mesh_builder_test" 64x64x96 >"$log" 2>&1 || rc=$?
    cat "$log"
    [[ $rc -eq 0 ]] || { echo "tools/engines/run.sh: mesh_builder_test exited with $rc" >&2; return 1; }
    grep -q '^STDGEN_ENGINES_MESH_BUILDER_TEST: PASS$' "$log" ||
        { echo "tools/engines/run.sh: mesh_builder_test printed no PASS line" >&2; return 1; }
    if grep -Eq 'Validation|VUID-' "$log"; then
        echo "tools/engines/run.sh: validation messages above" >&2
        return 1
    fi
    step_done "StdgenMeshBuilder.h test run"
}

check_godot4() {
    step "Godot 4 GDExtension build (godot_sample/godot4/build.sh)"
    godot_sample/godot4/build.sh
    step_done "Godot 4 GDExtension build"

    step "Godot 4 GDExtension load test (no Godot: stand-in get_proc_address)"
    local headers
    headers="$(cat "$target_dir/godot4/headers-dir.txt")"
    g++ -std=c++17 -Wall -Wextra -Werror -pedantic -g -isystem "$headers" tools/engines/godot4_load_test.cpp -ldl \
        -o "$out/godot4_load_test"
    "$out/godot4_load_test" godot_sample/godot4/bin/libstdgen_godot4.so "$headers/gdextension_interface.h"
    # Control: against a header that lacks one documented function the extension uses, the check must fail.
    grep -v '^ \* @name classdb_construct_object$' "$headers/gdextension_interface.h" >"$out/gdextension_interface_trimmed.h"
    if "$out/godot4_load_test" godot_sample/godot4/bin/libstdgen_godot4.so "$out/gdextension_interface_trimmed.h" \
        >"$out/godot4_load_control.log" 2>&1; then
        cat "$out/godot4_load_control.log"
        echo "tools/engines/run.sh: the load test passed against a header without classdb_construct_object" >&2
        return 1
    fi
    grep "classdb_construct_object" "$out/godot4_load_control.log" | sed 's/^/== engines: control failed as expected: /'
    # Exactly the entry symbol is exported.
    local exported
    exported="$(nm -D --defined-only godot_sample/godot4/bin/libstdgen_godot4.so | awk '$2 == "T" { print $3 }' | grep -v '^_' || true)"
    [[ "$exported" == "stdgen_godot4_init" ]] ||
        { echo "tools/engines/run.sh: libstdgen_godot4.so exports '$exported', want only stdgen_godot4_init" >&2; return 1; }
    echo "== engines: Godot 4 itself is not run (no Godot 4 binary on this machine)"
    step_done "Godot 4 GDExtension load test"
}

[[ "$what" == godot4 ]] || check_unreal
[[ "$what" == unreal ]] || check_godot4
echo "== engines: $what passed"
