#!/usr/bin/env bash
# The worked example of examples/batch/README.md.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=${1:-/tmp/mvpose-batch}
rm -rf "$root"; mkdir -p "$root"
mvpose synth "$root/walk1" --size 640x360 --frames 24:32 --seed 1 -q
mvpose synth "$root/walk2" --size 640x360 --frames 34:42 --seed 2 -q
mvpose synth "$root/walk3" --size 640x360 --frames 44:52 --seed 3 -q
cp "$here/manifest.toml" "$root/manifest.toml"
mvpose batch "$root/manifest.toml" --out "$root/out" --workers 2 -q
cat "$root/out/batch.md"
mvpose batch "$root/manifest.toml" --out "$root/out" --workers 2 -q   # skips complete sessions
