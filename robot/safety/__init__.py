"""What keeps the arm safe: limits, the latched stop, keep-out zones, motion checks, clearance and
the guarded arm."""
