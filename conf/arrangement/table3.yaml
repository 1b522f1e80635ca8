# @package _global_
# All three arrangements of Table 3 (one cell each).
arrangements:
  end_effector: [link9_end]
  two: [link5_end, link9_end]
  three: [link3_end, link6_end, link9_end]
