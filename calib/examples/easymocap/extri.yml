%YAML:1.0
---
names:
   - "01"
   - "02"
R_01: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 1.5707963267948966e+00, 0., 0. ]
Rot_01: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 6.1232339957367660e-17, -1., 0., 1.,
       6.1232339957367660e-17 ]
T_01: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0., 1.2, 2.5 ]
R_02: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 1.2091995761561452e+00, 1.2091995761561452e+00, 1.2091995761561452e+00 ]
T_02: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0., 1.2, 2.5 ]
