"""Shared pieces of the rig: wire messages, key expressions, session set-up, the service
runtime, the scene, and pose geometry."""
