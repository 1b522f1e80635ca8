# Hydra's basic launcher (the default): the jobs of a sweep one after the other, in this process.
defaults:
  - basic
