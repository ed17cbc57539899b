"""The REST API (``/api/v1``): routes one file per resource, schemas apart from the tables."""
