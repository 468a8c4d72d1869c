"""Hardware-in-the-loop interfaces: the virtual controller behind ports real hardware presents."""
