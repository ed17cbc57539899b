"""One router per resource; server/api/router.py mounts them under /api/v1."""
