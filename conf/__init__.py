"""The Hydra config tree, importable as ``normalstitch.conf`` (Hydra finds it so from an
installed package: the console scripts); ``src/normalstitch/conf`` links here."""
