"""Task-independent DAgger machinery shared by path2d and franka_pick."""
