"""The policy and its cache: DP-T model and vision encoder, the diffusion policy and its solvers, checkpoints, cache schedules, the cache plug-in, FLOPs."""
