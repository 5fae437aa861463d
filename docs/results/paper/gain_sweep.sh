#!/usr/bin/env bash
# Baseline test r(A) of GRDa / EKFa against the filter gain, on the paper-scale database.
# Shows which gains put the baselines where the paper's are (GRDa 0.491, EKFa 0.725).
# usage: docs/results/paper/gain_sweep.sh DATABASE.h5 WORKDIR   (about 2 min on 2 cores)
set -euo pipefail
db=$1; work=$2; mkdir -p "$work"
mg=${MARGNET:-margnet}
row() {  # name filter key value -> "filter key value r(A) r(X) r(Y) r(Z)"
  local name=$1 filt=$2 key=$3 val=$4 lower
  lower=$(echo "$filt" | tr 'A-Z' 'a-z')
  printf '[filter_config.%s]\n%s = %s\n' "$lower" "$key" "$val" > "$work/$name.toml"
  $mg dataset build "$db" --out "$work/$name.h5" --filters "$filt" --config "$work/$name.toml" --quiet >/dev/null
  $mg experiment baselines "$work/$name.h5" --out "$work/$name" --no-dask >/dev/null
  python3 - "$work/$name/results.json" "$filt" "$key" "$val" <<'PY'
import json, sys
res, filt, key, val = sys.argv[1:]
r = json.load(open(res))["tables"]["table4"][f"baseline:{filt}a"]["mean"]
print(f"| {filt}a | {key} = {val} | {r['A']:.3f} | {r['X']:.3f} | {r['Y']:.3f} | {r['Z']:.3f} |")
PY
}
echo "| baseline | gain | r(A) | r(X) | r(Y) | r(Z) |"
echo "|---|---|---:|---:|---:|---:|"
for b in 0.033 0.075 0.2 0.5 1.0 2.0 5.0; do row "grd_$b" GRD beta "$b"; done
for s in 1.0 0.5 0.2 0.1 0.05 0.02 0.01; do row "ekf_$s" EKF acc_noise "$s"; done
