# The trained policy beside the paper's laws and AFTC on the task it trained for: the square's first 20 s, motor 1
# hard-over from 10 s, gamma 0 to 0.6. Run from the checkout's root after examples/rl/train_ppo.py (the policy's
# path is relative to the working directory).
base: {duration: 20, fault_time: 10, motor: 1, reference: ramp}
laws: [flights/rl/ppo_hardover.npz, cismc, pid, aftc]
axes:
  gamma: {from: 0.0, to: 0.6, step: 0.05}
