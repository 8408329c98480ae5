"""The rig's embedded zenoh router (``python -m services.router``) and the secured lab network's
generator (``python -m services.router.secure``)."""
