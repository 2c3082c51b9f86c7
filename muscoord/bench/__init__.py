"""Speed measurements (`python -m runners.bench env | step | train`), the top layer: it may import any muscoord module.

    env.py          the env against a bare mj_step loop, and one control step's parts
    learners.py     updates/s of the TorchRL SACLoss reference, SB3 and the packed learner;
                    the packed training loop itself (muscoord.learners.packed)
    machine.py      the CPU, its matmul peaks, the FLOPs of a SAC update and the limits they set
    tables.py       the train tables and goal lines
    torchrl_sac.py  the TorchRL SACLoss learner the bench times as a reference (no run trains with it)
"""
