# Domain randomisation of expert rollouts (singer_core.sim.rollouts.RandomizationParams).
mass_scale: [0.7, 1.3]     # x nominal mass, uniform (SINGER: +-30%)
k_th_scale: [0.7, 1.3]     # x nominal thrust coefficient, uniform (+-30%)
position_noise: 0.4        # m, uniform +- per axis on the start position
velocity_noise: 0.4        # m/s, uniform +- per axis on the start velocity
attitude_noise_deg: 10.0   # start attitude rotated about a random axis by up to this
time_jitter: 0.5           # s, +- on each evenly spread start time along the branch
rollouts_per_branch: 4     # 2 s windows flown per branch
goal_hold_s: 2.0           # s of hover at the goal appended to each branch before start times are spread (stopping)
thrust_noise: 0.03         # std of noise on the applied normalized thrust (DART; the label stays the expert's)
rate_noise: 0.25           # rad/s, std of noise on the applied body rates, held one control step
