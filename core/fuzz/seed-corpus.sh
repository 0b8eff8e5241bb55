#!/usr/bin/env bash
# Seeds the fuzz corpus from the shared scenes and the project's RIB fixtures (kept out of git:
# the Aqsis scenes are GPL data, see shared/scenes/PROVENANCE.md).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
corpus="$here/corpus/parse"
mkdir -p "$corpus"
for dir in "$here/../../../shared/scenes" "$here/../../tests/scenes/rib"; do
  [ -d "$dir" ] || continue
  # Files over 64 KiB slow libFuzzer down without adding coverage.
  find "$dir" -type f \( -name '*.rib' -o -name '*.rib.gz' \) -size -64k -print0 |
    while IFS= read -r -d '' f; do cp "$f" "$corpus/$(echo "$f" | sha1sum | cut -c1-16)"; done
done
echo "seeded $(ls "$corpus" | wc -l) files into $corpus"
