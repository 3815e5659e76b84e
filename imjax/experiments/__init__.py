"""One module per experiment: which world, which system, which metrics, what a test is."""
