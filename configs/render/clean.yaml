# Rendering without the released code's absolute-unit near-plane quirk (bish_spec.md A4).
defaults:
  - default
  - _self_
mode: clean
