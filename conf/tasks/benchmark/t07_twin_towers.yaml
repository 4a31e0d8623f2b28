# Long horizon: two towers 4.5 blocks tall, six blocks apart; the best known solution uses 9 blocks.
name: t07_twin_towers
targets: [[-3.0, 4.5], [3.0, 4.5]]
