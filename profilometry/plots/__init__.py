"""profilometry/plots."""
