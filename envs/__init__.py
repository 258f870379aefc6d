"""MJX environments: the humanoid model builder and the tracking environment."""
