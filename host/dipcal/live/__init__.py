"""live view (filled in below)."""
