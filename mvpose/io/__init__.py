"""Reading users' footage and calibrations, writing exports; every write is atomic."""
