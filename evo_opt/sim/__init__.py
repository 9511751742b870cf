"""Simulation: the tasks and their experts, env groups, closed-loop evaluation, demonstrations, training, DAgger."""
