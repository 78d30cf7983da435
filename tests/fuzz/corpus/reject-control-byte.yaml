name: t[2J
