# Paper Table II: 4-fold cross-validation stratified by category, one repetition (fold seed 0).
folds: 4
repetitions: 1
seed: 0
examples_per_category: 2
batch_clouds: 4
