"""Engine model library and plant-side nodes of the LPRE start-up SIL bench."""

__version__ = "0.1.0"
