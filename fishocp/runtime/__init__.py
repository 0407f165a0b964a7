"""What a run needs from the machine: interrupts, CPU budgets, forked workers, the search cache."""
