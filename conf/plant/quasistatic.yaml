# For robots whose actuators are not joints (tendon-driven continuum robots, robot=tdcr2|tdcr3):
# after each command the physics runs until every joint is slower than settle_tol (rad/s), at most
# `substeps` physics steps; a step that did not settle is counted (episodes' unsettled_steps).
mode: quasistatic
substeps: 100
settle_tol: 0.001
