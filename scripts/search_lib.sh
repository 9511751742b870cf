# search PRESET NAME [hydra overrides]: one search of study preset PRESET as study PRESET-NAME, one
# torch thread, log in runs/PRESET-NAME.log, wall seconds in runs/PRESET-NAME.wall_s (sourced by the scripts)
search() {
    local preset=$1 name=$2; shift 2
    mkdir -p runs
    /usr/bin/time -f "%e" -o "runs/$preset-$name.wall_s" \
        python -m evo_opt.run study="$preset" study_name="$preset-$name" threads=1 "$@" > "runs/$preset-$name.log" 2>&1
}
