"""profilometry/extract."""
