"""profilometry/acquire."""
