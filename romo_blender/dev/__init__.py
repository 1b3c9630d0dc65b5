"""Developer tools, left out of the extension zip: stage evaluations against ground truth
(``eval``), speed benchmarks (``bench``) and the bpy driver that runs the add-on headless
(tests, ``bench``, ``process --blend``). In: the core's stages. Out: numbers and scenes."""
