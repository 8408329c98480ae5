"""The arbiter service: the assistive controller (assist), the linear blend (blend), the core
that steps them per state (arbiter) and its zenoh node (node)."""
