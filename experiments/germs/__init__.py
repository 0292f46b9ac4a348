"""The GERMS paper's experiments (Malmir et al. 2015): Fig. 7 (accuracy against steps, both arms, DQL vs
sequential vs random) and Table 2 (steps to reach an accuracy), over seeds.

Data: a folder of belief files {train,val,test}-{left,right}.pickle in the public format: the real
GERMS VGG-Beliefs folder, or the synthetic one this project renders (precompute/synth/germs_build.py,
built here when missing). One DQL model per arm is trained on the train split for every seed, all
seeds in one sweep (aodjax.sweep: jit(vmap(...)) sharded over the XLA devices), and evaluated from
every test frame; "step k" = k wrist moves after the first frame (k + 1 images fused).

settings: the config tables and the paper's numbers; runners: the accuracy curves (one sweep per arm,
shared by Fig. 7 and Table 2) and one function per experiment; report: Fig. 7's plot and the section of
results/report.md.
"""
