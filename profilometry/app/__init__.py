"""profilometry/app."""
