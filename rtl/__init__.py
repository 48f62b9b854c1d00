"""armreflex.rtl: the accelerator in Amaranth HDL, by role.

* :mod:`armreflex.rtl.gateware`: the components (MLP engine, interlock, top) and
  the engine's static schedule;
* :mod:`armreflex.rtl.harness`: simulation on Icarus through cocotb (runner,
  testbenches, the one valid/ready stream driver, test vectors);
* :mod:`armreflex.rtl.flow`: Verilog export and synthesis.
"""
