"""Hydra's primary configs (config, frontier) and their groups (acceptance, train recipes)."""
