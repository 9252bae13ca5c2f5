#!/usr/bin/env python3
"""Checks a Unity package's .meta files, as Unity needs them committed:

- every file and folder has a `<name>.meta` beside it;
- every `.meta` belongs to a file or folder (no orphans);
- each `.meta` says `fileFormatVersion: 2` and `guid: <32 lowercase hex digits>`, folders' also
  `folderAsset: yes`, and no GUID appears twice.

Entries Unity does not import get no .meta: names starting with "." and names ending with "~" (such as
`Samples~`; what is inside it is checked, since it is copied into a project with its .meta files).
Paths given with --ignore (relative to the package) are placeholders that are not committed, such as the
built library.

    tools/check-unity-meta.py [--ignore REL_PATH]... [PACKAGE_DIR]   (default: bindings/unity/com.stdgen.sdk)

Exits 0 and prints one OK line, or prints each problem and exits 1.
"""

import argparse
import os
import re
import sys

GUID = re.compile(r"^guid: ([0-9a-f]{32})$", re.M)


def check(package: str, ignore: set) -> list:
    problems = []
    guids = {}
    assets = 0

    def rel(p):
        return os.path.relpath(p, package)

    for root, dirs, files in os.walk(package):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(dirs + files):
            path = os.path.join(root, name)
            r = rel(path)
            if name.startswith(".") or r in ignore:
                continue
            if name.endswith(".meta"):
                asset = path[: -len(".meta")]
                if rel(asset) in ignore:
                    continue
                if not os.path.exists(asset):
                    problems.append(f"{r}: orphan .meta (no {rel(asset)})")
                    continue
                with open(path, encoding="utf-8", errors="replace") as f:
                    text = f.read()
                if not re.search(r"^fileFormatVersion: 2$", text, re.M):
                    problems.append(f"{r}: no 'fileFormatVersion: 2' line")
                found = GUID.findall(text)
                if len(found) != 1:
                    bad = re.findall(r"^guid:.*$", text, re.M)
                    problems.append(f"{r}: expected one 'guid: <32 lowercase hex digits>' line, found {bad or 'none'}")
                else:
                    g = found[0]
                    if g in guids:
                        problems.append(f"{r}: GUID {g} is also the GUID of {guids[g]}")
                    else:
                        guids[g] = r
                if os.path.isdir(asset) and not re.search(r"^folderAsset: yes$", text, re.M):
                    problems.append(f"{r}: the .meta of a folder lacks 'folderAsset: yes'")
                continue
            if name.endswith("~"):
                continue  # not imported by Unity (its contents are still walked)
            assets += 1
            if not os.path.isfile(path + ".meta"):
                problems.append(f"{r}: no {name}.meta")
    if assets == 0:
        problems.append(f"{package}: no files or folders to check")
    return problems, assets


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("package", nargs="?", default=None)
    ap.add_argument("--ignore", action="append", default=[])
    args = ap.parse_args()
    package = args.package or os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "bindings", "unity", "com.stdgen.sdk")
    package = os.path.normpath(package)
    if not os.path.isdir(package):
        print(f"check-unity-meta: {package} is not a folder", file=sys.stderr)
        return 1
    problems, assets = check(package, set(os.path.normpath(i) for i in args.ignore))
    for p in problems:
        print(f"check-unity-meta: {p}", file=sys.stderr)
    if problems:
        print(f"check-unity-meta: {len(problems)} problem(s) in {package}", file=sys.stderr)
        return 1
    print(f"check-unity-meta: OK: {assets} files and folders in {package}, each with a .meta and a unique GUID")
    return 0


if __name__ == "__main__":
    sys.exit(main())
