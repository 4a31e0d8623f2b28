MODULE BBRL
    !***********************************************************************
    ! bbrl robot backend: the RAPID side of robot/rws.py (paper Sec. 4.3).
    !
    ! Python (RWS 2.0) writes the PERS variables below and polls bDone:
    !   1. it writes the parameters (pTarget, pApproach, nShape, nMarker),
    !   2. sets bDone := FALSE, then nCmd := <command code>,
    !   3. main() runs the command, sets nStatus, resets nCmd := 0 and
    !      finally sets bDone := TRUE; Python then reads nStatus.
    ! Names, types and codes must match robot/rws.py (SYMBOLS, CMD_*,
    ! STATUS_*, SHAPE_CODES); tests/robot/test_robot_rws.py checks them.
    !
    ! Frames: wobjTask is the task frame (x along the construction line,
    ! z up, y into the block faces, mm). Python writes its user frame from
    ! the calibration (robot/calibration.py) before the first command.
    ! pTarget is the held block's centroid on its front face, in wobjTask.
    ! One tool per shape: its TCP is the held block's front-face centroid.
    !
    ! I/O (adapt to the cell): doVacuum switches the suction cup,
    ! diVacuumOk is the vacuum switch (1 = block held).
    !***********************************************************************

    ! --- command codes (robot/rws.py CMD_*) ---------------------------------
    CONST num CMD_NONE := 0;
    CONST num CMD_PICK := 1;
    CONST num CMD_PLACE := 2;
    CONST num CMD_RETREAT := 3;
    CONST num CMD_HOME := 4;

    ! --- status codes (robot/rws.py STATUS_*) -------------------------------
    CONST num STATUS_OK := 0;
    CONST num STATUS_PICK_FAILED := 1;
    CONST num STATUS_ERROR := 2;

    ! --- shape codes (robot/rws.py SHAPE_CODES) -----------------------------
    CONST num SHAPE_SQUARE := 1;
    CONST num SHAPE_TRAPEZOID := 2;

    ! --- the interface written and read by Python ---------------------------
    PERS num nCmd := 0;
    PERS bool bDone := TRUE;
    PERS num nStatus := 0;
    PERS num nShape := 1;
    PERS num nMarker := -1;
    PERS robtarget pTarget := [[0,0,100],[0.707107,0.707107,0,0],[0,0,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
    ! Offset from pTarget to the approach point (mm, in wobjTask): the block
    ! travels in a straight line from pTarget + pApproach to pTarget.
    PERS pos pApproach := [0,0,50];
    PERS wobjdata wobjTask := [FALSE,TRUE,"",[[0,0,0],[1,0,0,0]],[[0,0,0],[1,0,0,0]]];

    ! --- cell data (teach on the FlexPendant, not written by Python) --------
    ! Pick stations in wobj0: one block of each shape, marker facing the camera.
    PERS robtarget pPickSquare := [[400,-300,100],[0.707107,0.707107,0,0],[0,0,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
    PERS robtarget pPickTrapezoid := [[400,-400,100],[0.707107,0.707107,0,0],[0,0,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
    ! Tools: TCP at the held block's front-face centroid (L-shaped suction gripper).
    PERS tooldata tSquare := [TRUE,[[0,0,180],[1,0,0,0]],[0.6,[0,0,80],[1,0,0,0],0,0,0]];
    PERS tooldata tTrapezoid := [TRUE,[[0,0,180],[1,0,0,0]],[0.6,[0,0,80],[1,0,0,0],0,0,0]];
    CONST jointtarget jHome := [[0,-20,30,0,80,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
    ! Height (mm) above the pick station to approach and leave it.
    PERS num nPickClear := 80;
    PERS speeddata vFast := [250,100,5000,1000];
    PERS speeddata vSlow := [40,20,5000,1000];
    CONST num nSuckTime := 0.4;
    CONST num nReleaseTime := 0.4;

    VAR tooldata tCur;

    PROC main()
        ! Wait for commands forever; every command ends with bDone := TRUE.
        ConfL\Off;
        ConfJ\On;
        nCmd := CMD_NONE;
        bDone := TRUE;
        WHILE TRUE DO
            WaitUntil nCmd <> CMD_NONE;
            nStatus := STATUS_OK;
            TEST nCmd
            CASE CMD_PICK:
                Pick;
            CASE CMD_PLACE:
                Place;
            CASE CMD_RETREAT:
                Retreat;
            CASE CMD_HOME:
                GoHome;
            DEFAULT:
                TPWrite "BBRL: unknown command " \Num:=nCmd;
                nStatus := STATUS_ERROR;
            ENDTEST
            nCmd := CMD_NONE;
            bDone := TRUE;
        ENDWHILE
    ENDPROC

    PROC SelectTool()
        ! The tool of the shape in nShape.
        IF nShape = SHAPE_SQUARE THEN
            tCur := tSquare;
        ELSEIF nShape = SHAPE_TRAPEZOID THEN
            tCur := tTrapezoid;
        ELSE
            TPWrite "BBRL: unknown shape code " \Num:=nShape;
            nStatus := STATUS_ERROR;
        ENDIF
    ENDPROC

    PROC Pick()
        ! Approach the pick station from above, suck, check vacuum, leave upward.
        VAR robtarget pPick;
        SelectTool;
        IF nStatus <> STATUS_OK RETURN;
        IF nShape = SHAPE_SQUARE THEN
            pPick := pPickSquare;
        ELSE
            pPick := pPickTrapezoid;
        ENDIF
        TPWrite "BBRL: pick marker " \Num:=nMarker;
        MoveJ Offs(pPick, 0, 0, nPickClear), vFast, z10, tCur \WObj:=wobj0;
        MoveL pPick, vSlow, fine, tCur \WObj:=wobj0;
        SetDO doVacuum, 1;
        WaitTime nSuckTime;
        IF DInput(diVacuumOk) = 0 THEN
            ! Nothing held: release, leave, and let Python retry or abort.
            SetDO doVacuum, 0;
            MoveL Offs(pPick, 0, 0, nPickClear), vSlow, fine, tCur \WObj:=wobj0;
            nStatus := STATUS_PICK_FAILED;
            RETURN;
        ENDIF
        MoveL Offs(pPick, 0, 0, nPickClear), vSlow, z10, tCur \WObj:=wobj0;
    ERROR
        nStatus := STATUS_ERROR;
        SetDO doVacuum, 0;
        RETURN;
    ENDPROC

    PROC Place()
        ! Go to the approach point, move straight to the target, release.
        SelectTool;
        IF nStatus <> STATUS_OK RETURN;
        MoveJ Offs(pTarget, pApproach.x, pApproach.y, pApproach.z), vFast, z10, tCur \WObj:=wobjTask;
        MoveL pTarget, vSlow, fine, tCur \WObj:=wobjTask;
        SetDO doVacuum, 0;
        WaitTime nReleaseTime;
    ERROR
        nStatus := STATUS_ERROR;
        RETURN;
    ENDPROC

    PROC Retreat()
        ! Leave the placed block along the approach path, out of the camera's view.
        VAR robtarget pNow;
        SelectTool;
        IF nStatus <> STATUS_OK RETURN;
        pNow := CRobT(\Tool:=tCur \WObj:=wobjTask);
        MoveL Offs(pNow, pApproach.x, pApproach.y, pApproach.z), vSlow, z10, tCur \WObj:=wobjTask;
        MoveAbsJ jHome, vFast, z50, tool0;
    ERROR
        nStatus := STATUS_ERROR;
        RETURN;
    ENDPROC

    PROC GoHome()
        SetDO doVacuum, 0;
        MoveAbsJ jHome, vFast, fine, tool0;
    ERROR
        nStatus := STATUS_ERROR;
        RETURN;
    ENDPROC
ENDMODULE
