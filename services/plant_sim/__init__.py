"""microvib plant_sim service."""
