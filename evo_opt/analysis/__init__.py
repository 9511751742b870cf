"""Across searches: baselines, the methods table, latency, the open-loop screen, frontiers, reports and certificates."""
