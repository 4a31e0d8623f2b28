# Long horizon: two tall towers far apart; the best known solution uses 8 blocks.
name: t07_twin_towers
targets: [[-3.0, 3.5], [3.0, 3.5]]
