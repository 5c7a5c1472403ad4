#!/usr/bin/env bash
# Submit a planned cloudloop farm bake to Slurm (docs/FARM.md): each stage of DIR/plan.json as
# a job array (--array=0-(K-1)), each depending on the previous stage (afterok, killed if that
# dependency can never be met), then `cloudloop-farm link DIR`. Prints the link job's id.
#
#   scripts/slurm-bake.sh DIR [sbatch options for every job...]
#
# CLOUDLOOP_FARM: the cloudloop-farm binary (default: the one on PATH), on a path every node
# sees. Logs: DIR/logs/stage-S-I.log and DIR/logs/link.log.
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 DIR [sbatch options...]" >&2
  exit 2
fi
dir=$1
shift
farm=${CLOUDLOOP_FARM:-cloudloop-farm}
plan="$dir/plan.json"
if [ ! -r "$plan" ]; then
  echo "$0: $plan: no plan (run cloudloop-farm plan ... --work $dir first)" >&2
  exit 1
fi
mkdir -p "$dir/logs"
# "stages": [{"stage": S, "tasks": K}, ...] in order.
stages=$(tr -d ' \n\t' <"$plan" | grep -o '"stage":[0-9]*,"tasks":[0-9]*' | sed 's/"stage":\([0-9]*\),"tasks":\([0-9]*\)/\1:\2/')
if [ -z "$stages" ]; then
  echo "$0: $plan: no stages" >&2
  exit 1
fi
q() { printf '%q' "$1"; }
dep=()
for st in $stages; do
  s=${st%%:*}
  k=${st##*:}
  job=$(sbatch --parsable "$@" "${dep[@]}" --array="0-$((k - 1))" \
    --job-name="cloudloop-stage$s" --output="$dir/logs/stage-$s-%a.log" \
    --wrap="$(q "$farm") task $(q "$dir") --stage $s --index \$SLURM_ARRAY_TASK_ID")
  job=${job%%;*}
  echo "stage $s: job array $job ($k tasks)" >&2
  dep=(--dependency="afterok:$job" --kill-on-invalid-dep=yes)
done
job=$(sbatch --parsable "$@" "${dep[@]}" --job-name=cloudloop-link \
  --output="$dir/logs/link.log" --wrap="$(q "$farm") link $(q "$dir")")
job=${job%%;*}
echo "link: job $job" >&2
echo "$job"
