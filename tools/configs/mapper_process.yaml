# the static mapper in a process of its own (mapping.process), its detection process as by default
mapping:
  process: true
