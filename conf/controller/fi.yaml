# FI-k, fixed impedance (docs/experiment.md §4): the policy sets θ_eq only; every monoarticular
# stiffness is fixed at `stiffness` Nm/rad, no biarticular pair.
# Any stiffness: controller=fi controller.stiffness=450
name: fi
stiffness: 300
tag: fi${.stiffness}        # names the run folder: fi450
