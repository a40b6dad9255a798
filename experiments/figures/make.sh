#!/usr/bin/env bash
# Every figure kind of the command line, drawn on the compass gait (a minute):
#   experiments/figures/make.sh DEST [SOURCE_TREE]
# SOURCE_TREE (default: this checkout) is put first on PYTHONPATH, so that an
# older checkout (git worktree) draws the "before" pictures with the same venv.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"; root="$(cd "$here/../.." && pwd)"
dest="$(mkdir -p "$1" && cd "$1" && pwd)"; tree="${2:-$root}"
py="${PYTHON:-$root/.venv/bin/python}"; tmp="$(mktemp -d)"
cat > "$tmp/basin.toml" <<TOML
base = "$root/configs/compass.toml"
[basin]
steps = 40
tol = 1e-6
chunk = 512
batch = 64
[[basin.slices]]
coords = ["th_st", "thd_st"]
resolution = 21
half_widths = [0.2, 1.0]
[basin.survival]
radii = [0.05, 0.2, 0.5]
samples = 64
scale = { th_st = 0.1, thd_st = 0.5, thd_sw = 1.0 }
TOML
run() { (cd "$tree" && PYTHONPATH="$tree" "$py" -m jaxwalk.cli "$@"); }
run simulate "$root/configs/compass.toml" --steps 3 --out "$tmp/simulate"
run fixedpoint "$root/configs/compass.toml" --out "$tmp/fixedpoint"
run continue "$root/configs/compass.toml" --param slope --from 0.05 --to 0.07 --points 5 --out "$tmp/continue"
run basin "$tmp/basin.toml" --out "$tmp/basin"
for f in simulate/angles simulate/stick fixedpoint/angles fixedpoint/stick fixedpoint/eigenvalues \
         continue/bifurcation basin/slice_0_th_st_thd_st basin/survival; do
  cp "$tmp/$f.png" "$dest/$(echo "$f" | tr / _).png"
done
rm -rf "$tmp"
