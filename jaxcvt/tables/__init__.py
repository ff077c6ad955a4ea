"""Grid, vectorised build, HDF5 store and inversion of the transmission tables."""
