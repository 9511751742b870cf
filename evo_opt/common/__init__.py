"""What every room uses: atomic output files, command-line argument checks, process and thread counts, the paired sequential statistics."""
