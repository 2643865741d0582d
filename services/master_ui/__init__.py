"""microvib master_ui service."""
