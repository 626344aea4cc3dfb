"""Stage 4, eval: scripted policies, rollouts, outcome tables, the paper's tables, transfer studies,
rendering, plots and benchmarks."""
