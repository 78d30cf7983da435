name: t
start: {position: [0, 0, 0}
