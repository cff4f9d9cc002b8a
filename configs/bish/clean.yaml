# BiSH-PA with the released code's quirks fixed (bish_spec.md section 11).
defaults:
  - default
  - _self_
mode: clean
