"""The viz_bridge service."""
