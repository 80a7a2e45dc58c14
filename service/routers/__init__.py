"""One router per resource: the HTTP side of each resource module (``service/planning.py``, ``costmaps.py``,
``episodes.py``, ``served_models.py``); the routers translate HTTP to those modules' methods and nothing more."""
