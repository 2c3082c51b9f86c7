# No dashboard logger; metrics.csv and results.json are written all the same.
name: none
