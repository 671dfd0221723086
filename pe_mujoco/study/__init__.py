"""Layer 5: experiments. The training driver, reproduce, compare, sweep, bench, resumable jobs,
checkpoints, figures, reports and statistics."""
