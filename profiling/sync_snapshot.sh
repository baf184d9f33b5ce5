#!/usr/bin/env bash
# Copy HEAD's tracked files into a build snapshot folder (default /tmp/snap), touching only the files
# that differ, so that a build there is incremental and edits here during the build cannot reach it.
# Usage: bash profiling/sync_snapshot.sh [SNAPSHOT_DIR]; then: cd SNAPSHOT && BUILD=bdev bash profiling/build_for_device.sh
set -euo pipefail
cd "$(dirname "$0")/.."
SNAP=${1:-/tmp/snap}
STAGE=$(mktemp -d)
git archive HEAD | tar -x -C "$STAGE"
mkdir -p "$SNAP"
(cd "$STAGE" && find . -type f) | while read -r f; do
  if ! cmp -s "$STAGE/$f" "$SNAP/$f"; then mkdir -p "$(dirname "$SNAP/$f")" && cp "$STAGE/$f" "$SNAP/$f"; fi
done
# Files gone from HEAD leave the snapshot too (build folders and carried outputs stay).
(cd "$SNAP" && find . -type f -not -path "./bdev/*" -not -path "./.devbuild/*" -not -path "./.bench/*") | while read -r f; do
  [ -e "$STAGE/$f" ] || rm -f "$SNAP/$f"
done
rm -rf "$STAGE"
