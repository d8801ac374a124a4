"""Motion-capture adapters (OptiTrack NatNet)."""
