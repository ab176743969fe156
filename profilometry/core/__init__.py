"""profilometry/core."""
