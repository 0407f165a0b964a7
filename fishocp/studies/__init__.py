"""Sweeps and robustness studies on a Dask cluster."""
