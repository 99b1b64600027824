"""The model: beam mesh, elements, assembly, the assembled Model form, the arms and the physical effects."""
