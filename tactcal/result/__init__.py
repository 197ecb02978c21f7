"""The result: whether a frame is written, and the frame as its users read it.

``gate``         the validity gate: a frame is written only when the data support it
``coverage``     a frame judged against a simulated truth, and the coverage over seeds (bench)
``toolframe``    the tool frame, its YAML file and its loading API
``urdf_export``  the frame as a URDF fragment, a whole URDF or a xacro macro
``report``       PNG plots and the Markdown report; ``report_html`` the same as one page
"""
