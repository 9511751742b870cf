"""One search: the study runner, its storage and run folder, the redundancy prior, the open-loop bank, results, figures, the dashboard and the end-of-search report."""
