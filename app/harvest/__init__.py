"""The harvest loop: a state machine that observes, localises, picks and places fruit."""
