# The paper's PSB evaluation set: "285 high quality models that belong to 15 object categories" (section IV-A).
# The paper does not name them. We drop the four categories in which (almost) no model carries the full part set
# of its category (manifest: Bearing 20/20 models lack some label, Mech 20/20, Vase 20/20, Bust 19/20) and keep
# the other 15 (300 models; the paper's 285 = 15 x 19 suggests one model per category was left out, which one
# is not said).
name: psb15
defaults:
  - psb
  - _self_
categories: [Airplane, Ant, Armadillo, Bird, Chair, Cup, Fish, FourLeg, Glasses, Hand, Human, Octopus, Plier, Table, Teddy]
