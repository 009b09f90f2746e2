//! Objective gesture metrics as the GENEA numerical evaluations compute them (jerk, acceleration, histograms, Hellinger, APE/MAE, CCA, beat consistency, diversity, FGD).
