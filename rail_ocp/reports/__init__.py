"""Stage 6, reports: tables, summaries, plots, the paper reproduction and the real-line report."""
