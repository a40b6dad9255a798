"""``python -m jaxwalk.models``: rewrite ``schema.json`` from the zoo's models."""

from . import write

print(write())
