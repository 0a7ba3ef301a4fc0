# a list, not a mapping
- name: bad
- fleet: {robots: 2}
