# A hyper-redundant snake: n_links revolute joints with alternating twists
# (+pi/2, -pi/2), for scaling studies. Override with robot.snake.n_links=30.
name: snake
convention: standard
snake: {n_links: 20, a: 0.03, range: [-pi/2, pi/2]}
sites: [end]   # "end" means the last link's end site
