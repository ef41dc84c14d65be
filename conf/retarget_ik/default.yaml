# Gradient IK of the retargeting stage (runners/retarget.py): human fingertips (+ wrist -> palm)
# -> robot joints within limits. Shared by `python -m trackrl.retarget` and reward=dapg.
iterations: 1000         # Adam steps over all frames at once
lr: 0.05                 # on the unconstrained joint parameters (q = lo + (hi - lo) sigmoid(z))
palm_weight: 0.02        # ||palm - human wrist||^2 relative to the fingertip term (orients the hand)
smooth_weight: 0.1       # ||q_{t+1} - q_t||^2 within a sequence
chunk_frames: 20000      # frames optimised together (whole sequences); bounds memory on big data sets
