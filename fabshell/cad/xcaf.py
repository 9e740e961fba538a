"""STEP files with names, colours and groups, through OCCT's XCAF document (raw
OCP, so that fabshell writes and reads them the same on OCP 7.9 and 8.0).

The structure written (and read back by :func:`read_named_solids`): a root
product named after the file, one product per group (a mold: ``M01`` ...) in its
colour, one product per solid (an element: ``E0001`` ...) in the same colour,
each solid placed where it is (identity locations); or, without groups, the
solids directly under the root.  Names go on both the component and the
product it refers to (so that STEP's PRODUCT names carry them), colours as
XCAF's generic colour, sRGB.  Millimetres.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ExportError


def _document():
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFApp import XCAFApp_Application
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    app = XCAFApp_Application.GetApplication_s()
    app.NewDocument(TCollection_ExtendedString("MDTV-XCAF"), doc)
    app.InitDocument(doc)
    XCAFDoc_DocumentTool.SetLengthUnit_s(doc, 0.001)
    return (
        doc,
        XCAFDoc_DocumentTool.ShapeTool_s(doc.Main()),
        XCAFDoc_DocumentTool.ColorTool_s(doc.Main()),
    )


def _referred(label):
    from OCP.TDF import TDF_Label
    from OCP.XCAFDoc import XCAFDoc_ShapeTool

    if XCAFDoc_ShapeTool.IsReference_s(label):
        ref = TDF_Label()
        if XCAFDoc_ShapeTool.GetReferredShape_s(label, ref) and not ref.IsNull():
            return ref
    return label


def write_named_step(path: Path, named_shapes_mm, colours=None, groups=None) -> None:
    """STEP AP214, millimetres: ``named_shapes_mm`` ``[(name, TopoDS_Shape)]`` with
    ``colours`` ``[(r, g, b)]`` (0-1, sRGB) under the root, or ``groups``
    ``[(group name, [(name, shape)], (r, g, b))]``.  The shapes' faces are planes
    (their edges' parameter curves are not written).  Raises :class:`ExportError`."""
    from OCP.BRep import BRep_Builder
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor
    from OCP.STEPCAFControl import STEPCAFControl_Controller, STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TopoDS import TopoDS_Compound
    from OCP.XCAFDoc import XCAFDoc_ColorType

    from .occ import quiet_occt

    quiet_occt()  # OCCT's transfer statistics on stdout
    doc, shapes, colour_tool = _document()

    def compound(parts):
        c = TopoDS_Compound()
        b = BRep_Builder()
        b.MakeCompound(c)
        for p in parts:
            b.Add(c, p)
        return c

    def name_and_colour(label, name: str, rgb=None) -> None:
        for lab in (label, _referred(label)):  # the same label twice when not a reference
            TDataStd_Name.Set_s(lab, TCollection_ExtendedString(name))
            if rgb is not None:
                col = Quantity_Color(*map(float, rgb), Quantity_TypeOfColor.Quantity_TOC_sRGB)
                colour_tool.SetColor(lab, col, XCAFDoc_ColorType.XCAFDoc_ColorGen)

    if groups is None:
        tree = [(None, list(named_shapes_mm), colours)]
    else:
        tree = [(g, members, [colour] * len(members)) for g, members, colour in groups]
    root = shapes.AddShape(compound([s for _, members, _ in tree for _, s in members]), False)
    name_and_colour(root, Path(path).stem)
    for gname, members, cols in tree:
        parent = root
        if gname is not None:
            parent = shapes.AddComponent(root, compound([s for _, s in members]))
            name_and_colour(parent, gname, cols[0] if cols else None)
            parent = _referred(parent)
        for i, (name, shape) in enumerate(members):
            name_and_colour(
                shapes.AddComponent(parent, shape), name, None if cols is None else cols[i]
            )
    shapes.UpdateAssemblies()
    STEPCAFControl_Controller.Init_s()
    Interface_Static.SetCVal_s("write.step.unit", "MM")
    Interface_Static.SetCVal_s("write.step.schema", "AP214IS")
    # no 2D parameter curves (PCURVE) of the edges on their faces: every face is a
    # plane, on which a reader finds them at once; they were half the file and of the
    # memory OCCT's STEP model takes (190 kB a solid with them, 100 kB without)
    Interface_Static.SetIVal_s("write.surfacecurve.mode", 0)
    try:
        w = STEPCAFControl_Writer()
        w.SetColorMode(True)
        w.SetNameMode(True)
        if not w.Transfer(doc, STEPControl_StepModelType.STEPControl_AsIs):
            raise ExportError(f"cannot write {path}: OCCT's STEP writer refused the assembly")
        if w.Write(str(path)) != IFSelect_RetDone:
            raise ExportError(f"cannot write {path}")
    finally:
        Interface_Static.SetIVal_s("write.surfacecurve.mode", 1)


def read_named_solids(path: Path) -> list[tuple[str, tuple, object]]:
    """Every solid of the STEP file ``path`` with its product name and colour:
    ``[(name, (r, g, b) sRGB or None, located TopoDS_Solid)]``, in file order;
    the group (mold) each lies in is the name of its parent product, as
    ``name`` keeps only the solid's own."""
    return [(n, c, s) for n, c, s, _ in read_tree(path)]


def read_tree(path: Path) -> list[tuple[str, tuple | None, object, str | None]]:
    """As :func:`read_named_solids`, each with its parent product's name (None at the
    root): ``[(name, colour, solid, group)]``.  Raises :class:`ExportError` (a file
    OCCT cannot read)."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Quantity import Quantity_ColorRGBA, Quantity_TypeOfColor
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_AsciiString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS
    from OCP.XCAFDoc import XCAFDoc_ColorTool, XCAFDoc_ColorType, XCAFDoc_ShapeTool

    from .occ import quiet_occt
    from .ocp import Sequence_TDF_Label

    quiet_occt()
    doc, shapes, _ = _document()
    r = STEPCAFControl_Reader()
    r.SetColorMode(True)
    r.SetNameMode(True)
    if r.ReadFile(str(path)) != IFSelect_RetDone or not r.Transfer(doc):
        raise ExportError(f"OCCT cannot read {path} as STEP")

    def name_of(label) -> str:
        attr = TDataStd_Name()
        if label.FindAttribute(TDataStd_Name.GetID_s(), attr):
            return TCollection_AsciiString(attr.Get()).ToCString()
        return ""

    def colour_of(*labels):
        col = Quantity_ColorRGBA()
        for lab in labels:
            for kind in (XCAFDoc_ColorType.XCAFDoc_ColorGen, XCAFDoc_ColorType.XCAFDoc_ColorSurf):
                if XCAFDoc_ColorTool.GetColor_s(lab, kind, col):
                    return col.GetRGB().Values(Quantity_TypeOfColor.Quantity_TOC_sRGB)
        return None

    out = []

    def walk(labels, location, group):
        for i in range(labels.Length()):
            lab = labels.Value(i + 1)
            ref = _referred(lab)
            loc = location.Multiplied(XCAFDoc_ShapeTool.GetLocation_s(lab))
            if XCAFDoc_ShapeTool.IsAssembly_s(ref):
                kids = Sequence_TDF_Label()
                XCAFDoc_ShapeTool.GetComponents_s(ref, kids)
                walk(kids, loc, name_of(ref) or name_of(lab))
                continue
            shape = XCAFDoc_ShapeTool.GetShape_s(ref).Moved(loc)
            ex = TopExp_Explorer(shape, TopAbs_SOLID)
            while ex.More():
                out.append(
                    (
                        name_of(ref) or name_of(lab),
                        colour_of(lab, ref),
                        TopoDS.Solid(ex.Current()),
                        group,
                    )
                )
                ex.Next()

    free = Sequence_TDF_Label()
    shapes.GetFreeShapes(free)
    walk(free, TopLoc_Location(), None)
    return out
