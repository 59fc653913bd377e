#!/usr/bin/env bash
# Builds the Python package of an earlier commit into a folder, for benches/compare.py --baseline:
#
#     bash scripts/baseline.sh COMMIT FOLDER       # then: python benches/compare.py --baseline FOLDER
#
# FOLDER/regiontrack is that commit's python/regiontrack with its compiled core, built in the release
# profile as `pip install .` builds it; FOLDER/COMMIT names the commit. The build runs in a temporary
# git worktree with its own target directory (target/baseline), so the current build is left alone.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -ne 2 ]; then
    echo "usage: bash scripts/baseline.sh COMMIT FOLDER" >&2
    exit 2
fi
root=$PWD
commit=$(git rev-parse --verify "$1^{commit}")
folder=$2
tree=$(mktemp -d)
git worktree add --quiet --detach "$tree" "$commit"
trap 'git -C "$root" worktree remove --force "$tree"' EXIT
(cd "$tree" && cargo build --quiet --release --features python --lib --target-dir "$root/target/baseline")
mkdir -p "$folder"
rm -rf "$folder/regiontrack"
cp -r "$tree/python/regiontrack" "$folder/regiontrack"
cp "$root/target/baseline/release/libregiontrack.so" "$folder/regiontrack/_core.abi3.so"
git log -1 --format='%H %s' "$commit" > "$folder/COMMIT"
echo "built $(cut -c1-12 "$folder/COMMIT") in $folder/regiontrack"
