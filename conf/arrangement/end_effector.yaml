# @package _global_
# Table 3, arrangement 1: the end effector of continuum9.
arrangements:
  end_effector: [link9_end]
