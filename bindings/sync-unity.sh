#!/usr/bin/env bash
# The C# bindings have one source, bindings/csharp/Stdgen.cs; the Unity package carries a copy (a UPM
# package is often installed from a tarball or a git URL of its own folder, where a link would break).
#   bindings/sync-unity.sh          write the copy
#   bindings/sync-unity.sh --check  fail if the copy differs (bindings/run.sh runs this)
set -euo pipefail
cd "$(dirname "$0")"
src=csharp/Stdgen.cs
dst=unity/com.stdgen.sdk/Runtime/Stdgen.cs
if [[ "${1:-}" == "--check" ]]; then
    if ! cmp -s "$src" "$dst"; then
        echo "sync-unity: $dst differs from $src: run bindings/sync-unity.sh and commit" >&2
        exit 1
    fi
    echo "sync-unity: $dst is the same as $src"
else
    cp "$src" "$dst"
    echo "sync-unity: copied $src to $dst"
fi
