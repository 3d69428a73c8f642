"""Ground-station toolkit."""
