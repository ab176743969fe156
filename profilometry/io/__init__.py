"""profilometry/io."""
