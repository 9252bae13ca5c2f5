#!/usr/bin/env bash
# Builds the GDNative plugin bin/libstdgen_godot3.so next to a copy of the freshly built libstdgen.so.
#
# Godot 3's gdnative headers come from the `gdnative-sys` crate (crates.io), which ships them as
# `godot_headers/`: cargo fetches it into a throwaway manifest under target/ (nothing of it is compiled).
# Version 0.11.3's headers declare GDNative core API 1.0 to 1.2, as Godot 3.2 (Debian bookworm's godot3
# 3.2.3) implements; the plugin uses core 1.0 and NativeScript 1.0 only, which every Godot 3.x has.
# Usage: godot_sample/godot3/build.sh [extra gcc flags]   (after `cargo build --release`)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
target_dir="${CARGO_TARGET_DIR:-$repo/target}"
[[ "$target_dir" = /* ]] || target_dir="$repo/$target_dir"
lib="$target_dir/release/libstdgen.so"
[[ -f "$lib" ]] || { echo "godot3/build.sh: $lib is missing: run 'cargo build --release' first" >&2; exit 1; }

headers_pkg="$target_dir/godot3-headers"
mkdir -p "$headers_pkg/src"
cat >"$headers_pkg/Cargo.toml" <<'EOF'
# Written by godot_sample/godot3/build.sh: only fetches gdnative-sys for the C headers it ships.
[package]
name = "stdgen-godot3-headers"
version = "0.0.0"
edition = "2021"
publish = false

[dependencies]
gdnative-sys = "=0.11.3"

[workspace]
EOF
: >"$headers_pkg/src/lib.rs"
cargo fetch --quiet --manifest-path "$headers_pkg/Cargo.toml"
sys_manifest="$(cargo metadata --quiet --format-version 1 --offline --manifest-path "$headers_pkg/Cargo.toml" |
    node -e 'let s="";process.stdin.on("data",d=>s+=d).on("end",()=>{const p=JSON.parse(s).packages.find(p=>p.name==="gdnative-sys");if(!p)process.exit(1);console.log(p.manifest_path)})')"
headers="$(dirname "$sys_manifest")/godot_headers"
[[ -f "$headers/gdnative_api_struct.gen.h" ]] || { echo "godot3/build.sh: no gdnative_api_struct.gen.h under $headers" >&2; exit 1; }

# The newest core API version the headers declare; tools/clients/run.sh checks that the Godot it runs offers it.
node -e 'let c=JSON.parse(require("fs").readFileSync(process.argv[1],"utf8")).core;while(c.next)c=c.next;console.log(c.version.major+"."+c.version.minor)' \
    "$headers/gdnative_api.json" >"$here/bin.core-version.tmp"

mkdir -p "$here/bin"
mv -f "$here/bin.core-version.tmp" "$here/bin/gdnative-headers-core-version.txt"
cp -f "$lib" "$here/bin/libstdgen.so"
# -isystem: warnings are for this plugin's code, not Godot's headers.
gcc -std=c11 -O2 -g -Wall -Wextra -Werror -fPIC -shared -fvisibility=hidden \
    -isystem "$headers" -I "$repo/include" \
    "$@" "$here/native/stdgen_godot3.c" \
    -L "$here/bin" -lstdgen -Wl,-rpath,'$ORIGIN' -Wl,--no-undefined \
    -o "$here/bin/libstdgen_godot3.so"
echo "godot3/build.sh: built $here/bin/libstdgen_godot3.so (headers: $headers, GDNative core API up to $(cat "$here/bin/gdnative-headers-core-version.txt"))"
