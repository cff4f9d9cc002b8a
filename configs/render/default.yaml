# Multi-view surfel rendering (bish_spec.md 3.3): 256x256 images, focal = image size, the released code's clipping.
image_size: 256
focal: null           # null = image_size (paper: f_g = w_g)
near: 0.1             # metres (released code; 'clean' mode scales it with the cloud size)
far: 5.0
oriented: true        # oriented surfel disks; false = screen-space disks
cull_backfaces: false
mode: fidelity
