"""microvib controller service."""
