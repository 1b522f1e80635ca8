# @package _global_
# Table 3, arrangement 2: the end of link 5 and the end effector.
arrangements:
  two: [link5_end, link9_end]
