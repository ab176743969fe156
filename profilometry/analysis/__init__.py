"""profilometry/analysis."""
