# A taller vertical structure off-centre.
name: t02_tower
targets: [[-2.0, 4.5]]
