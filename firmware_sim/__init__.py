"""The virtual controller: fixed-point firmware and the simulated hardware it drives (issue 4)."""
