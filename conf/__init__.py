"""kmfjax's Hydra configs. In an installed package this folder is ``kmfjax/conf`` and Hydra finds it as
``pkg://kmfjax.conf`` (a package: Hydra needs this file to import it); see ``pyproject.toml``."""
