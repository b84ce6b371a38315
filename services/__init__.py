"""sensorimotor services: thin processes that wire library code to the Zenoh bus."""
