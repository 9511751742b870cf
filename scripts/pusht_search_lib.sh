# search NAME [hydra overrides]: one Push-T M=8 search as study pusht_m8-NAME, one torch thread,
# log in runs/pusht_m8-NAME.log, wall seconds in runs/pusht_m8-NAME.wall_s (sourced by the scripts)
search() {
    local name=$1; shift
    mkdir -p runs
    /usr/bin/time -f "%e" -o "runs/pusht_m8-$name.wall_s" \
        python -m evo_opt.run study_name="pusht_m8-$name" threads=1 "$@" > "runs/pusht_m8-$name.log" 2>&1
}
