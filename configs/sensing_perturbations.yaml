# The sensing perturbations `ankle sensing events` runs (docs/gait-events.md): each a patch of
# `sensing.foot` over the project configuration's foot. The force models never see them.
none: {}
# white noise on each module's load, 10 N SD (the randomised scenario set's Gaussian sensing
# reaches 10 N; the paper's force model tests at 3.79 N MAE)
force-noise: {perturbation: {force_noise_N: 10.0}}
# steady field drift, 0.5 uT/s SD over channels (`ankle sensing walk`'s default)
drift: {magnetometer: {drift_uT_per_s: 0.5}}
# a tenth of each module's load carried over to the other module by the plate
cross-talk: {perturbation: {module_cross_talk_fraction: 0.1}}
# fore-aft shear of 0.2 N per N of normal load (the fore-aft ground reaction peaks near a fifth
# of the vertical in walking) and an off-axis mediolateral 0.05 N/N: untested in the paper
shear: {perturbation: {shear_ap_N_per_N: 0.2, shear_ml_N_per_N: 0.05}}
