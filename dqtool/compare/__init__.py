"""``dqtool compare``: several skinning methods posed side by side on one frame, measured and drawn.

- :mod:`dqtool.compare.figures`: the radial, volume and seam figures of a posed closed mesh (plain numpy; the
  benchmarks' scene figures live here too);
- :mod:`dqtool.compare.session`: pose the chosen skin with every method, choose the joint, time the methods;
- :mod:`dqtool.compare.render`: the picture (matplotlib, Agg; imported only by ``dqtool compare``);
- :mod:`dqtool.compare.report`: the figures as a text table or JSON.
"""
