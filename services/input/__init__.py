"""The input service."""
