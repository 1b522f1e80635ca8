# The paper's setting: joint positions follow the commands exactly (mjx.kinematics).
mode: kinematic
