#!/usr/bin/env bash
# Runs stdgen's real clients against the freshly built library, as scripts/test does:
#   browser  three.js in headless Chromium loads target/demo/character.glb, checks meshes, names, counts and
#            attributes against the GLB's JSON, refuses broken copies (self-test), saves
#            target/browser-check/character.png
#   godot3   builds the GDNative plugin (godot_sample/godot3/build.sh), runs the demo headless
#            (godot3-server --no-window, --stdgen-test: counts vs the C ABI, clockwise winding, a game loop
#            that runs during generation, refused bad input), shows that the winding test fails on a plugin
#            left in glTF's winding, and renders once under Xvfb to target/godot3/character.png
# Usage: tools/clients/run.sh [browser|godot3|all]   (default all; after `cargo build --release`)
# Needs what scripts/setup installs (chromium, godot3, godot3-server, xvfb, tools/browser-check/node_modules).
set -euo pipefail
cd "$(dirname "$0")/../.."
repo="$PWD"
what="${1:-all}"
case "$what" in browser | godot3 | all) ;; *)
    echo "tools/clients/run.sh: unknown client '$what' (browser, godot3 or all)" >&2
    exit 2
    ;;
esac
target_dir="${CARGO_TARGET_DIR:-target}"
[[ "$target_dir" = /* ]] || target_dir="$repo/$target_dir"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
export STDGEN_VALIDATION="${STDGEN_VALIDATION:-1}"
GODOT3_SERVER="${GODOT3_SERVER:-godot3-server}"
GODOT3="${GODOT3:-godot3}"
GODOT_TIMEOUT_S=60

step_started=0
step() {
    step_started=$EPOCHREALTIME
    echo "== clients: $1"
}
step_done() { awk -v a="$step_started" -v b="$EPOCHREALTIME" -v s="$1" 'BEGIN { printf "== clients: %s took %.1f s\n", s, b - a }'; }

check_browser() {
    local glb="$target_dir/demo/character.glb"
    [[ -f "$glb" ]] || { echo "tools/clients/run.sh: $glb is missing: cargo run --release -- generate --out $glb" >&2; return 1; }
    # The demo GLB is the default `generate`: baked textures (TEXCOORD_0, TANGENT) and the face overlays.
    step "three.js in Chromium (the default generate: baked textures, iris and brow/lash overlays)"
    node tools/browser-check/check.mjs "$glb" "$target_dir/browser-check/character.png" --require-face --self-test
    step_done "three.js in Chromium"
    # The same with vertex colours, so COLOR_0 is required and compared too.
    step "three.js in Chromium, GLB with COLOR_0 (--no-textures: vertex colours at the game budgets; grid 128x128x192)"
    local colour_glb="$target_dir/browser-check/character-colours.glb"
    mkdir -p "$target_dir/browser-check"
    "$target_dir/release/stdgen" generate --no-textures --grid 128x128x192 --out "$colour_glb" 2>"$target_dir/browser-check/character-colours.log" ||
        { cat "$target_dir/browser-check/character-colours.log" >&2; return 1; }
    node tools/browser-check/check.mjs "$colour_glb" "$target_dir/browser-check/character-colours.png" --require-attribute=COLOR_0 --self-test
    step_done "three.js in Chromium, GLB with COLOR_0"
}

# Runs Godot with a clean user-data folder, a fixed locale and no audio; fails on a timeout, a non-zero exit,
# any engine or script error line, or a missing `$2` line. Output goes to $3.
run_godot() {
    local binary="$1" want="$2" log="$3"
    shift 3
    local rc=0
    LANG=en_US.UTF-8 XDG_DATA_HOME="$target_dir/godot3/userdata" \
        timeout "$GODOT_TIMEOUT_S" "$@" --audio-driver Dummy --path godot_sample/godot3 >"$log" 2>&1 || rc=$?
    cat "$log"
    if [[ $rc -eq 124 ]]; then
        echo "tools/clients/run.sh: $binary did not finish within $GODOT_TIMEOUT_S s" >&2
        return 1
    fi
    if [[ $rc -ne 0 ]]; then
        echo "tools/clients/run.sh: $binary exited with $rc" >&2
        return 1
    fi
    if grep -E '^(SCRIPT )?(ERROR|WARNING):' "$log" >&2; then
        echo "tools/clients/run.sh: $binary printed the error/warning lines above" >&2
        return 1
    fi
    grep -q "^$want: PASS" "$log" || { echo "tools/clients/run.sh: $binary printed no '$want: PASS' line" >&2; return 1; }
}

check_godot3() {
    mkdir -p "$target_dir/godot3"
    echo "== clients: $($GODOT3_SERVER --version) ($GODOT3_SERVER), $($GODOT3 --version) ($GODOT3)"
    step "Godot 3 winding self-test (plugin left in glTF's counter-clockwise winding must fail)"
    godot_sample/godot3/build.sh -DSTDGEN_GODOT3_SELF_TEST_KEEP_GLTF_WINDING
    local log="$target_dir/godot3/selftest.log" rc=0
    LANG=en_US.UTF-8 XDG_DATA_HOME="$target_dir/godot3/userdata" timeout "$GODOT_TIMEOUT_S" \
        "$GODOT3_SERVER" --no-window --audio-driver Dummy --path godot_sample/godot3 --stdgen-test --stdgen-textures=0 >"$log" 2>&1 || rc=$?
    if [[ $rc -ne 1 ]] || ! grep -q "^STDGEN_GODOT3_TEST: FAIL .*as Godot's clockwise front faces" "$log"; then
        cat "$log"
        echo "tools/clients/run.sh: the Godot 3 test did not catch the unconverted winding (exit $rc)" >&2
        return 1
    fi
    grep -o "body: only [^;]*" "$log" | sed 's/^/== clients: refused as expected: /'
    step_done "Godot 3 winding self-test"

    step "Godot 3 plugin build"
    godot_sample/godot3/build.sh
    step_done "Godot 3 plugin build"

    step "Godot 3 headless test, vertex colours ($GODOT3_SERVER --no-window --stdgen-textures=0)"
    run_godot "$GODOT3_SERVER" STDGEN_GODOT3_TEST "$target_dir/godot3/test-colours.log" \
        "$GODOT3_SERVER" --no-window --stdgen-test --stdgen-textures=0
    step_done "Godot 3 headless test, vertex colours"

    step "Godot 3 headless test, baked textures and the face ($GODOT3_SERVER --no-window, textures 512)"
    run_godot "$GODOT3_SERVER" STDGEN_GODOT3_TEST "$target_dir/godot3/test.log" \
        "$GODOT3_SERVER" --no-window --stdgen-test
    # The headers the plugin was compiled against must not be newer than the Godot that loads it.
    local headers_core
    headers_core="$(cat godot_sample/godot3/bin/gdnative-headers-core-version.txt)"
    if ! grep -Eq "^stdgen: Godot GDNative core API( [0-9.]+)* ${headers_core//./\\.}( |\$)" "$target_dir/godot3/test.log"; then
        echo "tools/clients/run.sh: the gdnative headers declare core API $headers_core, which this Godot does not offer" \
            "($(grep '^stdgen: Godot GDNative core API' "$target_dir/godot3/test.log"))" >&2
        return 1
    fi
    echo "== clients: gdnative headers' core API $headers_core is offered by $($GODOT3_SERVER --version)"
    step_done "Godot 3 headless test"

    step "Godot 3 screenshot (xvfb-run $GODOT3)"
    local png="$target_dir/godot3/character.png"
    rm -f "$png"
    run_godot "$GODOT3" STDGEN_GODOT3_SCREENSHOT "$target_dir/godot3/screenshot.log" \
        xvfb-run -a -s "-screen 0 1024x768x24" "$GODOT3" "--stdgen-screenshot=$png" --stdgen-look=20,0
    [[ -s "$png" ]] || { echo "tools/clients/run.sh: $png was not written" >&2; return 1; }
    step_done "Godot 3 screenshot"
}

[[ "$what" == godot3 ]] || check_browser
[[ "$what" == browser ]] || check_godot3
echo "== clients: $what passed"
