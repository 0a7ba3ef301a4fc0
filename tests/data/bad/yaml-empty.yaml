# an empty file
# nothing here
