"""What people look at: the scene's names, the snapshot of the cell, the live viser scene and the
rerun recordings."""
