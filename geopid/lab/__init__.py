"""The lab: in-process flights (:mod:`~geopid.lab.offline`), the paper study (:mod:`~geopid.lab.study`),
benchmarks (:mod:`~geopid.lab.bench`), the UDP fault proxy, the link-fault study and the soak.

The only code of the project allowed to import both ``companion`` and ``sim_bridge``
(docs/ARCHITECTURE.md section 1).
"""
