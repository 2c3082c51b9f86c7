# TorchRL's CSVLogger: one file per metric under <run dir>/csv/.
name: csv
