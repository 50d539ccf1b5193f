"""The study runner: the paper's RQ1-RQ4 protocol (grid, hyper-parameter search, repetitions,
statistics, tables, explanations) over the four forecasters, on a local pool or a Ray cluster."""
