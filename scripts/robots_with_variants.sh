#!/usr/bin/env bash
# A robot directory in Metamorph's layout holding the first N robots of SRC
# (sorted by name, as `pretrain` takes them) and K variants of each
# (`morph generate --variants KIND --of ROBOT --count K --seed SEED`):
#   scripts/robots_with_variants.sh SRC N K KIND SEED OUT
# e.g. the augmented-base probe of configs/bases/flat-mujoco-aug30-kin.toml:
#   scripts/robots_with_variants.sh ../shared/unimal/train 30 2 kinematic 1 runs/aug30-kin
# OUT must not exist; it is written under OUT.tmp and renamed when complete.
set -euo pipefail
src=${1:?usage: robots_with_variants.sh SRC N K KIND SEED OUT}
n=${2:?N}; k=${3:?K}; kind=${4:?KIND}; seed=${5:?SEED}; out=${6:?OUT}
B=${BIN:-target/release/morphadapt}
[[ -e $out ]] && { echo "robots_with_variants.sh: $out exists" >&2; exit 1; }
tmp=$out.tmp
rm -rf "$tmp"
mkdir -p "$tmp/xml" "$tmp/metadata"
mapfile -t files < <(cd "$src/xml" && LC_ALL=C ls -1 -- *.xml | head -n "$n")
(( ${#files[@]} == n )) || { echo "robots_with_variants.sh: $src/xml holds ${#files[@]} robots, not $n" >&2; exit 1; }
for f in "${files[@]}"; do
  name=${f%.xml}
  cp "$src/xml/$f" "$tmp/xml/"
  cp "$src/metadata/$name.json" "$tmp/metadata/"
  "$B" morph generate --variants "$kind" --of "$src/xml/$f" --count "$k" --seed "$seed" \
    --out "$tmp/v" > /dev/null
  mv "$tmp"/v/xml/* "$tmp/xml/"
  mv "$tmp"/v/metadata/* "$tmp/metadata/"
  rm -rf "$tmp/v"
done
mv "$tmp" "$out"
echo "$out: $(ls "$out/xml" | wc -l) robots"
