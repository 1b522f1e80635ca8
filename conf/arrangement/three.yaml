# @package _global_
# Table 3, arrangement 3: the ends of links 3 and 6 and the end effector.
arrangements:
  three: [link3_end, link6_end, link9_end]
