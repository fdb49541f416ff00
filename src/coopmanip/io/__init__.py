"""Files a run writes: the HDF5 results format, and atomic writes of files and whole output folders."""
