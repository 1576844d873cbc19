"""Maps drawn by others -> obstacles of a scenario (``ntrailer import``, docs/maps.md).

One reader per format (``svg``, ``geojson``, ``wkt``, ``grid`` for MovingAI ``.map`` files
and black-and-white images) turns a file into a ``polygons.MapShapes``; ``polygons`` grows
and simplifies the obstacles into segments (never shrinking them), and ``importer`` builds
the scenario document.
"""
