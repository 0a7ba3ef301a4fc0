# a bare string
just some words
