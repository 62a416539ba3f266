"""See a catch: a live or offline 3-D view of the cell in Rerun (``catchlab view``; docs/view.md)."""
