"""Monte Carlo robustness campaigns: distributions, batched runs on Dask, Parquet, summaries."""
