type: circles
cols: 4
rows: 11
spacing: 10.0e-6
