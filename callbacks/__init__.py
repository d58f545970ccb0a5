"""Lightning callbacks for ogm_lightning."""
