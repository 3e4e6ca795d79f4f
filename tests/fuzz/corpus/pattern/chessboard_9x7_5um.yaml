# A chessboard of 9 x 7 inner corners, 5 um squares (a 10 x 8 square rig, 50 x 40 um): fits a 1000x field.
type: chessboard
cols: 9
rows: 7
spacing: 5.0e-6
