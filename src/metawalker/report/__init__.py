"""Reports: stick-figure frames and GIFs, plots and tables."""
