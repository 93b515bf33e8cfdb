# @package _global_
# The paper's settings for dreamerv3 on mountaincar (Appendix D: DreamerV3's own configuration,
# learning rate 4e-5, gamma 0.997, "interaction with the real environment limited to 256",
# read here as algo.train_ratio = 256; docs/dreamerv3.md).
paper_settings: {env: mountaincar, algo: dreamerv3}   # checked against env.name, algo.name
episodes: 100
