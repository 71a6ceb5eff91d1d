# Your own classes: classes=file classes.path=FILE, a TSV of `id<TAB>name<TAB>r<TAB>g<TAB>b` rows, ids 1..K-1
name: file
path: ???
num_classes: ${semmap.num_classes:file,${classes.path}}
