name: tÿþ
