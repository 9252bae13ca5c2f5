#!/usr/bin/env bash
# Builds the Godot 4 GDExtension bin/libstdgen_godot4.so next to a copy of the freshly built libstdgen.so.
#
# Godot 4's gdextension_interface.h and extension_api.json come from the `gdextension-api` crate
# (crates.io, used by godot-rust), which ships them per Godot version under versions/<v>/res/: cargo fetches
# it into a throwaway manifest under target/ (nothing of it is compiled). Version 0.2.2 has Godot 4.1 to
# 4.4; the extension is built against 4.3's (`compatibility_minimum = "4.3"` in stdgen.gdextension).
# native/gen_api.mjs turns extension_api.json into gen/godot_api.h (method hashes, type sizes, enum values).
# Usage: godot_sample/godot4/build.sh [extra g++ flags]   (after `cargo build --release`)
# It compiles and links the extension; it does not run it: no Godot 4 binary is installable here.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
target_dir="${CARGO_TARGET_DIR:-$repo/target}"
[[ "$target_dir" = /* ]] || target_dir="$repo/$target_dir"
lib="$target_dir/release/libstdgen.so"
[[ -f "$lib" ]] || { echo "godot4/build.sh: $lib is missing: run 'cargo build --release' first" >&2; exit 1; }
godot_version="4.3"

headers_pkg="$target_dir/godot4-headers"
mkdir -p "$headers_pkg/src"
cat >"$headers_pkg/Cargo.toml" <<'TOML'
# Written by godot_sample/godot4/build.sh: only fetches gdextension-api for the C header and API JSON it ships.
[package]
name = "stdgen-godot4-headers"
version = "0.0.0"
edition = "2021"
publish = false

[dependencies]
gdextension-api = "=0.2.2"

[workspace]
TOML
: >"$headers_pkg/src/lib.rs"
cargo fetch --quiet --manifest-path "$headers_pkg/Cargo.toml"
api_manifest="$(cargo metadata --quiet --format-version 1 --offline --manifest-path "$headers_pkg/Cargo.toml" |
    node -e 'let s="";process.stdin.on("data",d=>s+=d).on("end",()=>{const p=JSON.parse(s).packages.find(p=>p.name==="gdextension-api");if(!p)process.exit(1);console.log(p.manifest_path)})')"
res="$(dirname "$api_manifest")/versions/$godot_version/res"
[[ -f "$res/gdextension_interface.h" && -f "$res/extension_api.json" ]] ||
    { echo "godot4/build.sh: no gdextension_interface.h / extension_api.json under $res" >&2; exit 1; }

mkdir -p "$here/bin" "$target_dir/godot4/gen"
node "$here/native/gen_api.mjs" "$res/extension_api.json" "$target_dir/godot4/gen/godot_api.h"
# Where the headers are, for tools/engines/run.sh's load test.
echo "$res" >"$target_dir/godot4/headers-dir.txt"
cp -f "$lib" "$here/bin/libstdgen.so"
# -isystem: warnings are for this extension's code, not Godot's header.
g++ -std=c++17 -O2 -g -Wall -Wextra -Werror -pedantic -fPIC -shared -fvisibility=hidden \
    -isystem "$res" -I "$target_dir/godot4/gen" -I "$repo/include" -I "$repo/unreal_sample/Source/StdgenRuntime/Public" \
    "$@" "$here/native/stdgen_godot4.cpp" \
    -L "$here/bin" -lstdgen -Wl,-rpath,'$ORIGIN' -Wl,--no-undefined \
    -o "$here/bin/libstdgen_godot4.so"
echo "godot4/build.sh: built $here/bin/libstdgen_godot4.so (Godot $godot_version headers: $res)"
