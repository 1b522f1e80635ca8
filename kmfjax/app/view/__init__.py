"""How one looks at a run: tables, figures and drawings of what a run left on disk.

``show`` (``kmfjax-show``: a run's or sweep's tables and standard figures), ``show_tracking`` (the
same for tracking runs), ``render`` (``kmfjax-render``: a traced episode as frames, GIF or MP4),
``render_tdcr`` (its drawing of a tendon robot) and ``notebook`` (the notebooks' parameters and
saved figures). May import ``kmfjax.app.config`` and ``kmfjax.app.store``; nothing is imported here
(import the modules).
"""
