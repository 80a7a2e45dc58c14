"""Running the service beyond one process: PostgreSQL, replicas and a proxy (``deploy.local``)."""
