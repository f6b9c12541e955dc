"""Built-in sweep grids (TOML, read by ``slungload.sweep.grid.load_grid``) and the paper's Tables 1
and 2 (``paper_tables.csv``) that the sweep's tables are compared with."""
