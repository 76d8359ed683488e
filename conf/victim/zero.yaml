# the lifeless opponent
spec: zero
