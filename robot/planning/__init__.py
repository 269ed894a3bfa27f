"""Where the arm goes: grasp poses and the views it takes of a fruit."""
