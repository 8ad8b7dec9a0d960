"""wbsafe."""
